"""Every frame the IMU model sent, accounted for: delivered to the PC or dropped, and by whom.

The relay forwards bytes, not frames: a frame dies when one of its bytes is lost (a UART
framing error or break drops the byte; a full FIFO drops it) or changed (a flipped bit the UART
cannot see). The framer watches exactly the bytes the PC gets, so it sees every change the PC's
decoder rejects. For each sent frame this module finds, in order:

  delivered         the PC decoder got it, byte for byte
  corrupted         the PC decoder accepted it with changed samples (the stock frame has no
                    check; the framer accepted it too)
  dropped[where]    the PC decoder never got it; `where` is the first counter, in this order,
                    that counted something while it was on the wire (window: its first start
                    bit to 2 characters after its end; for the framer, to the end of the next
                    frame, where a search finds its lock again):
                      imu_wire  the relay's IMU receiver (framing errors, breaks, overruns)
                      fifo      the PC FIFO was full (fifo_lost)
                      framer    the framer (bad frame, resync, missing)
                      pc_link   the framer counted it good, but the PC did not get it
                      counter_gap  no relay counter moved (a floating, silent line): the PC
                                decoder's counter-gap count is what saw it
  unaccounted       none of the above (must not happen)

Also: frames the PC accepted that were never sent (`phantom`: assembled from damaged bytes),
frames received twice (`duplicated`), whether the FPGA's framer and the PC decoder agree, and
for every fault interval how many clean frames after it the framer needed to count a good
frame again (`resync`, at most 1 wanted).
"""
from fractions import Fraction

from protocol import COUNTER_MODULO, FRAME_END, FRAME_LEN, FRAME_START, SAMPLE_MAX
from protocol.attitude import ATT_END, ATT_LEN, ATT_START
from protocol.status import STATUS_END, STATUS_LEN, STATUS_N, STATUS_START, STATUS_VERSION

from sim.uart_line import PS
WIRE = ("imu_framing_errors", "imu_breaks", "imu_overruns")
FRAMER = ("framer_bad", "framer_resyncs", "framer_missing")
NEAR_WINDOW = 64   # sent frames searched for a damaged copy of a received one
WHERE = ("imu_wire", "fifo", "framer", "pc_link", "counter_gap")

__all__ = ["account", "frame_positions", "imu_part", "telemetry", "WHERE"]


def _valid_imu(buf, p):
    if buf[p + FRAME_LEN - 1] != FRAME_END:
        return False
    counter = buf[p + 1] << 8 | buf[p + 2]
    return counter < COUNTER_MODULO and all(
        (buf[p + 3 + 2 * i] << 8 | buf[p + 4 + 2 * i]) <= SAMPLE_MAX for i in range(6))


def frame_positions(buf, other=None):
    """Start offsets of the IMU frames protocol.decode.StreamDecoder finds in `buf` (same
    scan); `other` maps extra start bytes to callables (buf, p) -> frame length or 0."""
    from protocol.attitude import crc16_ccitt
    out, p, n = [], 0, len(buf)
    while p < n:
        b = buf[p]
        if b == FRAME_START and p + FRAME_LEN <= n and _valid_imu(buf, p):
            out.append(p)
            p += FRAME_LEN
            continue
        if b == ATT_START and p + ATT_LEN <= n and buf[p + ATT_LEN - 1] == ATT_END:
            counter = buf[p + 1] << 8 | buf[p + 2]
            crc = buf[p + 12] << 8 | buf[p + 13]
            if counter < COUNTER_MODULO and crc16_ccitt(bytes(buf[p + 1:p + 12])) == crc:
                p += ATT_LEN
                continue
        if (b == STATUS_START and p + STATUS_LEN <= n and buf[p + STATUS_LEN - 1] == STATUS_END
                and buf[p + 1] == STATUS_VERSION and buf[p + 2] == STATUS_N
                and crc16_ccitt(bytes(buf[p + 1:p + STATUS_LEN - 3]))
                == buf[p + STATUS_LEN - 3] << 8 | buf[p + STATUS_LEN - 2]):
            p += STATUS_LEN
            continue
        if other and b in other:
            k = other[b](buf, p)
            if k:
                p += k
                continue
        p += 1
    return out


def imu_part(pc_bytes):
    """The PC stream with the relay's own frames (attitude, status) that the host decoder
    finds taken out: the IMU bytes the relay forwarded (on a clean line, what the IMU sent)."""
    from protocol.decode import decode_bytes
    log = decode_bytes(bytes(pc_bytes))
    cuts = sorted([(int(o), ATT_LEN) for o in log.att_offset]
                  + [(int(o), STATUS_LEN) for o in log.status_offset])
    keep, p = bytearray(), 0
    for off, n in cuts:
        keep += pc_bytes[p:off]
        p = off + n
    return bytes(keep + pc_bytes[p:])


def _exact(indices, j, sent, t_r):
    """The first sent frame at index >= j among `indices` (equal bytes) that had started on
    the wire by t_r, or None."""
    import bisect
    p = bisect.bisect_left(indices, j)
    if p < len(indices) and sent[indices[p]][0] <= t_r:
        return indices[p]
    return None


def _sent_frames(imu_bytes, starts_ps, bit_ps):
    """[(start_ps, end_ps, bytes)] of the frames in the IMU's own (clean) stream."""
    frames = []
    for p in frame_positions(imu_bytes):
        frames.append((starts_ps[p], starts_ps[p + FRAME_LEN - 1] + 10 * bit_ps,
                       bytes(imu_bytes[p:p + FRAME_LEN])))
    return frames


def _mask(names):
    from gateware.layouts import STATUS_COUNTERS
    return sum(1 << STATUS_COUNTERS.index(n) for n in names)


def _deltas(status_log):
    """[(t_ps, mask)] from a log of (t_ps, status value): bit i of mask set when counter i
    of gateware.layouts.STATUS_COUNTERS changed (they only count up, or hold at 0xFFFF)."""
    from gateware.layouts import STATUS_BITS, STATUS_COUNTERS
    full = (1 << STATUS_BITS) - 1
    prev, out, wrapped = 0, [], set()
    for t, v in status_log:
        x, m = prev ^ v, 0
        if x:
            for i in range(len(STATUS_COUNTERS)):
                s = STATUS_BITS * i
                if (x >> s) & full:
                    m |= 1 << i
                    if (v >> s) & full < (prev >> s) & full:
                        wrapped.add(STATUS_COUNTERS[i])
            out.append((t, m))
        prev = v
    return out, sorted(wrapped)


def _moved(deltas, names, lo, hi):
    """Did any counter in `names` increase at a time in [lo, hi]?"""
    import bisect
    mask = _mask(names)
    i = bisect.bisect_left(deltas, (lo,))
    while i < len(deltas) and deltas[i][0] <= hi:
        if deltas[i][1] & mask:
            return True
        i += 1
    return False


def account(imu_bytes, starts_ps, bit_ps, pc, status_log, intervals=(), other=None):
    """The fate of every sent frame.

    imu_bytes   what the IMU model sent; starts_ps[i] the wire time of byte i's start bit
    bit_ps      the IMU's bit time on the wire
    pc          bytes the PC received (sim.backends.PcStream: .data, .t_start in ps)
    status_log  [(t_ps, value)]: every change of the relay's status port (one integer)
    intervals   [(kind, start_ps, end_ps)] of the injected faults
    """
    sent = _sent_frames(imu_bytes, starts_ps, bit_ps)
    buf = bytes(pc.data)
    recv = [(pc.t_start[p], buf[p:p + FRAME_LEN]) for p in frame_positions(buf, other)]
    deltas, wrapped = _deltas(status_log)

    # match received frames to sent ones, in order (the relay never reorders bytes). An
    # exact copy is looked up by its bytes, however many frames were lost before it (an
    # unplugged IMU loses hundreds); a damaged one is searched among the next few only.
    fate = [None] * len(sent)
    phantom = duplicated = corrupted = 0
    where_sent = {}
    for i, (_, _, sdata) in enumerate(sent):
        where_sent.setdefault(sdata, []).append(i)
    j = 0
    seen = set()
    for t_r, data in recv:
        k, best = _exact(where_sent.get(data, ()), j, sent, t_r), FRAME_LEN
        if k is None:
            best = None
            for i in range(j, min(len(sent), j + NEAR_WINDOW)):
                s0, s1, sdata = sent[i]
                if s0 > t_r:
                    break
                same = sum(a == b for a, b in zip(sdata, data))
                if same >= FRAME_LEN - 4 and (best is None or same > best):
                    k, best = i, same
        if k is None:
            if data in seen:
                duplicated += 1
            else:
                phantom += 1
            continue
        seen.add(data)
        fate[k] = "delivered" if best == FRAME_LEN else "corrupted"
        corrupted += best != FRAME_LEN
        j = k + 1

    # a lost frame between two frames the PC got: the PC decoder's counter gap sees it
    got = [i for i, f in enumerate(fate) if f is not None]
    first_got, last_got = (got[0], got[-1]) if got else (len(sent), -1)
    dropped = {w: 0 for w in WHERE}
    unaccounted = 0
    margin = 20 * bit_ps
    for i, (s0, s1, _) in enumerate(sent):
        if fate[i] is not None:
            continue
        nxt = sent[i + 1][1] + margin if i + 1 < len(sent) else s1 + 10 * margin
        if _moved(deltas, WIRE, s0, s1 + margin):
            where = "imu_wire"
        elif _moved(deltas, ("fifo_lost",), s0, s1 + margin):
            where = "fifo"
        elif _moved(deltas, FRAMER, s0, nxt):
            where = "framer"
        elif _moved(deltas, ("framer_good",), s0, s1 + margin):
            where = "pc_link"
        elif first_got < i < last_got:
            where = "counter_gap"
        else:
            unaccounted += 1
            fate[i] = "unaccounted"
            continue
        dropped[where] += 1
        fate[i] = where

    delivered = sum(f == "delivered" for f in fate)
    return {
        "frames_sent": len(sent), "frames_delivered": delivered,
        "frames_corrupted": corrupted, "dropped": dropped, "unaccounted": unaccounted,
        "phantom": phantom, "duplicated": duplicated, "status_wrapped": wrapped,
        "resync": _resync(sent, fate, deltas, intervals, bit_ps,
                          _saturated_at(status_log, "framer_good")),
    }, fate




def _saturated_at(status_log, name):
    """The first time counter `name` of the status port held 0xFFFF, or None."""
    from gateware.layouts import STATUS_BITS, STATUS_COUNTERS
    shift, full = STATUS_BITS * STATUS_COUNTERS.index(name), (1 << STATUS_BITS) - 1
    return next((t for t, v in status_log if (v >> shift) & full == full), None)


def _resync(sent, fate, deltas, intervals, bit_ps, blind_from=None):
    """Per fault interval: clean frames after it until the framer counted one good. From
    `blind_from` on (framer_good saturated) the framer's good frames are invisible, so the
    faults after it are counted as `unmeasured`, not as resync failures."""
    if blind_from is not None:
        unmeasured = sum(b >= blind_from for _, _, b in intervals)
        intervals = [iv for iv in intervals if iv[2] < blind_from]
    else:
        unmeasured = 0
    if not intervals:
        return {"faults": 0, "max_frames": 0, "over_one": 0, "unmeasured": unmeasured}
    spans = sorted((a, b) for _, a, b in intervals)
    starts = [s0 for s0, _, _ in sent]
    import bisect
    worst, over, n = 0, 0, 0
    for _, a, b in intervals:
        k = bisect.bisect_left(starts, b)
        lost = 0
        while k < len(sent):
            s0, s1, _ = sent[k]
            j = bisect.bisect_left(spans, (s1 + 1,))
            dirty = any(x < s1 and y > s0 for x, y in spans[max(0, j - 64):j])
            if not dirty:
                if _moved(deltas, ("framer_good",), s0, s1 + 40 * bit_ps):
                    break
                lost += 1
            k += 1
            if lost > 8:
                break
        if k >= len(sent):
            continue                      # nothing clean after it before the run ended
        n += 1
        worst = max(worst, lost)
        over += lost > 1
    return {"faults": n, "max_frames": worst, "over_one": over, "unmeasured": unmeasured}


def telemetry(pc, status_log, pc_bit_ps):
    """The relay's status frames on the PC stream against the status port and the PC decoder.

    For each status frame: `port` - its counters equal the status port's value at the moment
    its first byte was taken (within two PC bits before its start bit on the line); `host` -
    its framer_good equals the IMU frames the PC decoder got before it on the stream. Returns
    {"frames", "port_agree", "port_differ", "host_agree", "host_differ", "last": counters of
    the last status frame or None}."""
    import bisect

    import numpy as np

    from gateware.layouts import unpack_status
    from protocol.decode import decode_bytes

    log = decode_bytes(bytes(pc.data))
    before = np.searchsorted(log.offset, log.status_offset).tolist()
    times = [t for t, _ in status_log]
    res = {"frames": len(log.status), "port_agree": 0, "port_differ": 0, "host_agree": 0,
           "host_differ": 0, "last": dict(log.status[-1].counters) if log.status else None}
    for st, off, n_before in zip(log.status, log.status_offset.tolist(), before):
        t = pc.t_start[off]
        lo = bisect.bisect_right(times, t - 2 * pc_bit_ps) - 1
        hi = bisect.bisect_right(times, t)
        values = [status_log[i][1] for i in range(max(lo, 0), hi)] or [0]
        ok = any(unpack_status(v) == st.counters for v in values)
        res["port_agree" if ok else "port_differ"] += 1
        res["host_agree" if st.counters["framer_good"] == n_before else "host_differ"] += 1
    return res
