"""Status frame: the relay's link-health counters, sent to the PC (relays built with --status).

    offset  size  field
    0       1     'S' (0x53)                         STATUS_START
    1       1     version (STATUS_VERSION = 1)
    2       1     number of counters N (STATUS_N = 12): the frame is 9 + 2 N bytes
    3       1     sequence number, +1 per status frame sent, mod 256 (a lost frame shows as a gap)
    4       2 N   the counters in STATUS_COUNTERS order, uint16 big-endian each
    4+2N    2     saturation flags, bit i set: counter i is at 0xFFFF and stopped there
    6+2N    2     CRC-16/CCITT-FALSE (protocol.attitude.crc16_ccitt) over bytes 1 .. 5+2N
    8+2N    1     'Z' (0x5A)                         STATUS_END

The counters are the relay's (gateware/relay.py, `IMURelay.status`), counted since reset,
16 bits each and saturating: a counter that reaches 0xFFFF stays there and is flagged, it
never wraps, so a host can always tell "many" from "few".

The PC asks for one frame with the single byte STATUS_REQUEST (0x05, ASCII ENQ) on its line
to the relay. The relay answers at the next gap between IMU frames and does not forward the
byte to the IMU. 0x05 is none of the IMU's commands: not a stock key ('#', ' ', '%'..'-',
the menu's digits and letters), not a configuration byte (0x10-0x1F), not a character of a
calibration command ('!', '@'..'O').
"""
from dataclasses import dataclass

from .attitude import crc16_ccitt
from .wire import FRAME_END, FrameError

__all__ = ["STATUS_START", "STATUS_END", "STATUS_VERSION", "STATUS_COUNTERS", "STATUS_N",
           "STATUS_BITS", "STATUS_MAX", "STATUS_LEN", "STATUS_REQUEST", "RelayStatus",
           "encode_status", "decode_status"]

STATUS_START = 0x53           # 'S'
STATUS_END = FRAME_END        # 'Z'
STATUS_VERSION = 1
STATUS_REQUEST = 0x05         # ENQ, PC -> relay
STATUS_COUNTERS = (
    "imu_framing_errors",   # IMU bytes whose stop bit was low
    "imu_breaks",           # IMU line held low for a whole character or more
    "imu_overruns",         # IMU bytes the receiver lost (its consumer was not ready)
    "framer_good",          # good IMU frames
    "framer_bad",           # frames that broke lock (bad window where a frame should end)
    "framer_missing",       # frames missing by the counter field, in lock (+32768 per bad counter)
    "framer_resyncs",       # locks found away from the expected boundary (first one included)
    "fifo_lost",            # IMU bytes lost because the PC FIFO was full
    "pc_errors",            # framing errors and breaks on the PC's line to the relay
    "pc_lost",              # PC bytes lost because the IMU-bound FIFO was full
    "att_sent",             # attitude frames sent to the PC (--kalman relays; else 0)
    "att_dropped",          # attitude frames dropped for want of a gap (--kalman; else 0)
)
STATUS_N = len(STATUS_COUNTERS)
STATUS_BITS = 16
STATUS_MAX = (1 << STATUS_BITS) - 1
STATUS_LEN = 9 + 2 * STATUS_N          # 33
_BODY = slice(1, 6 + 2 * STATUS_N)      # what the CRC covers


@dataclass(frozen=True)
class RelayStatus:
    """One status frame: `seq` (0..255) and `counters` ({name: count} in STATUS_COUNTERS order)."""
    seq: int
    counters: dict

    @property
    def saturated(self):
        """Names of the counters that reached STATUS_MAX (they no longer count)."""
        return [n for n in STATUS_COUNTERS if self.counters[n] == STATUS_MAX]

    def __hash__(self):
        return hash((self.seq, tuple(self.counters[n] for n in STATUS_COUNTERS)))


def encode_status(status):
    c = status.counters
    if sorted(c) != sorted(STATUS_COUNTERS) or not 0 <= status.seq <= 0xFF:
        raise FrameError("status needs seq 0..255 and exactly the STATUS_COUNTERS")
    if any(not 0 <= c[n] <= STATUS_MAX for n in STATUS_COUNTERS):
        raise FrameError(f"status counters are 0..{STATUS_MAX}")
    flags = sum(1 << i for i, n in enumerate(STATUS_COUNTERS) if c[n] == STATUS_MAX)
    body = bytes((STATUS_VERSION, STATUS_N, status.seq))
    body += b"".join(c[n].to_bytes(2, "big") for n in STATUS_COUNTERS) + flags.to_bytes(2, "big")
    return (bytes((STATUS_START,)) + body + crc16_ccitt(body).to_bytes(2, "big")
            + bytes((STATUS_END,)))


def status_from_fields(seq, values):
    return RelayStatus(int(seq), dict(zip(STATUS_COUNTERS, (int(v) for v in values))))


def decode_status(frame):
    """RelayStatus of one whole status frame, or FrameError."""
    frame = bytes(frame)
    if len(frame) != STATUS_LEN or frame[0] != STATUS_START or frame[-1] != STATUS_END:
        raise FrameError(f"not a {STATUS_LEN}-byte 'S'...'Z' status frame")
    if frame[1] != STATUS_VERSION or frame[2] != STATUS_N:
        raise FrameError(f"status frame version {frame[1]} with {frame[2]} counters; this "
                         f"decoder reads version {STATUS_VERSION} with {STATUS_N}")
    if crc16_ccitt(frame[_BODY]) != int.from_bytes(frame[-3:-1], "big"):
        raise FrameError("status frame CRC mismatch")
    values = [int.from_bytes(frame[4 + 2 * i:6 + 2 * i], "big") for i in range(STATUS_N)]
    return status_from_fields(frame[3], values)
