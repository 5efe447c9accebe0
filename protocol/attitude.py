"""Attitude frame: the FPGA's own Kalman result, sent to the PC after each good IMU frame.

    offset  size  field
    0       1     'K' (0x4B)
    1       2     counter of the IMU frame it was computed from (big-endian, 15 bits)
    3       2     pitch, int16 big-endian, LSB = ANGLE_LSB_RAD (binary angle: 65536 = one turn)
    5       2     roll, int16, same scale
    7       2     pitch gyro bias estimate, int16, LSB = BIAS_LSB_RAD_S (2**-16 turn/s)
    9       2     roll gyro bias estimate, int16, same scale
    11      1     status flags (STATUS_*)
    12      2     CRC-16/CCITT-FALSE over bytes 1..11, big-endian
    14      1     'Z' (0x5A)
"""
import math
from dataclasses import dataclass

from .wire import COUNTER_MODULO, FRAME_END, FrameError

__all__ = [
    "ATT_START", "ATT_END", "ATT_LEN", "ANGLE_LSB_RAD", "BIAS_LSB_RAD_S",
    "STATUS_PITCH_DEGENERATE", "STATUS_ROLL_DEGENERATE", "STATUS_GAP", "STATUS_SATURATED",
    "STATUS_CALIB_WRITTEN", "STATUS_PROGRAM_SHIFT", "STATUS_PROGRAM_MASK", "PROGRAMS", "program_status",
    "program_of",
    "Attitude", "crc16_ccitt", "encode_attitude", "decode_attitude",
]

ATT_START = 0x4B              # 'K'
ATT_END = FRAME_END           # 'Z'
ATT_LEN = 15
ANGLE_LSB_RAD = 2 * math.pi / 65536
BIAS_LSB_RAD_S = 2 * math.pi / 65536   # 2**-16 turn/s: +-180 deg/s, 0.0055 deg/s

STATUS_PITCH_DEGENERATE = 1 << 0   # accelerations gave no pitch angle: prediction only
STATUS_ROLL_DEGENERATE = 1 << 1
STATUS_GAP = 1 << 2                # IMU counter skipped before this frame
STATUS_SATURATED = 1 << 3          # an internal value saturated in this update
STATUS_CALIB_WRITTEN = 1 << 4      # a calibration register was written since the previous frame
# bits 5-6: the index in PROGRAMS of the datapath program that computed the frame
STATUS_PROGRAM_SHIFT = 5
STATUS_PROGRAM_MASK = 0x3 << STATUS_PROGRAM_SHIFT
PROGRAMS = ("seed", "gkf", "gkf-atomic")   # the datapath programs a --kalman build can run


def program_status(name):
    """The status bits every attitude frame of program `name` carries."""
    return PROGRAMS.index(name) << STATUS_PROGRAM_SHIFT


def program_of(status):
    """The datapath program that produced an attitude frame ("program 3": none defined)."""
    k = (status & STATUS_PROGRAM_MASK) >> STATUS_PROGRAM_SHIFT
    return PROGRAMS[k] if k < len(PROGRAMS) else f"program {k}"


@dataclass(frozen=True)
class Attitude:
    counter: int
    pitch: int          # raw int16 fields; multiply by the LSB constants for SI units
    roll: int
    pitch_bias: int
    roll_bias: int
    status: int

    @property
    def program(self):
        return program_of(self.status)

    @property
    def pitch_rad(self):
        return self.pitch * ANGLE_LSB_RAD

    @property
    def roll_rad(self):
        return self.roll * ANGLE_LSB_RAD


def crc16_ccitt(data, crc=0xFFFF):
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final XOR."""
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def _i16(v):
    if not -32768 <= v <= 32767:
        raise FrameError(f"attitude field {v} does not fit int16")
    return (v & 0xFFFF).to_bytes(2, "big")


def encode_attitude(att):
    if not 0 <= att.counter < COUNTER_MODULO or not 0 <= att.status <= 0xFF:
        raise FrameError("attitude counter or status out of range")
    body = (att.counter.to_bytes(2, "big") + _i16(att.pitch) + _i16(att.roll)
            + _i16(att.pitch_bias) + _i16(att.roll_bias) + bytes((att.status,)))
    return bytes((ATT_START,)) + body + crc16_ccitt(body).to_bytes(2, "big") + bytes((ATT_END,))


def decode_attitude(frame):
    frame = bytes(frame)
    if len(frame) != ATT_LEN or frame[0] != ATT_START or frame[-1] != ATT_END:
        raise FrameError("not a 15-byte 'K'...'Z' attitude frame")
    body = frame[1:12]
    if crc16_ccitt(body) != int.from_bytes(frame[12:14], "big"):
        raise FrameError("attitude frame CRC mismatch")
    s16 = lambda i: int.from_bytes(body[i:i + 2], "big", signed=True)  # noqa: E731
    counter = int.from_bytes(body[0:2], "big")
    if counter >= COUNTER_MODULO:
        raise FrameError("attitude counter has bit 15 set")
    return Attitude(counter, s16(2), s16(4), s16(6), s16(8), body[10])
