"""`host calibrate --send PORT`: a calibration into the Kalman datapath's registers.

Each register goes out as one calibration command (protocol/calibration.py, 9 bytes); the
datapath takes it between two samples and sets STATUS_CALIB_WRITTEN in the next attitude
frame, which is the acknowledgement. Registers are sent one at a time, each after the previous
one's acknowledgement, so every write is confirmed (a command the FPGA rejected, e.g. for a bad
CRC on a noisy line, shows up as a missing acknowledgement, not as a silently wrong register).
"""
import math
import time

from protocol.attitude import Attitude, STATUS_CALIB_WRITTEN
from protocol.calibration import (ACC_OFFSET_LSB_COUNTS, GYRO_OFFSET_LSB_COUNTS,
                                  GYRO_SCALE_LSB_TURN_S, REG, encode_calibration)
from protocol.decode import StreamDecoder

from . import serial_io

__all__ = ["register_values", "send_calibration", "NoAcknowledgement"]


class NoAcknowledgement(RuntimeError):
    """No attitude frame acknowledged a calibration write in time (one-line message)."""


def _u16(x):
    return min(max(int(round(x)), 0), 0xFFFF)


def register_values(cal):
    """[(register name, value)] for a host.calibration.Calibration: the zero-g and zero-rate
    offsets (Q10.6 counts) and the gyro scales. The accelerometer scales are written as 0, so
    that the datapath keeps following the range in force (its defaults); a gyro scale equal to
    the LISY300AL default within its LSB is written as 0 too."""
    from gateware.kalman_program import GYRO_SCALE_DEFAULT
    out = [(f"acc_offset_{a}", _u16(b / ACC_OFFSET_LSB_COUNTS))
           for a, b in zip(("ax", "ay", "az"), cal.acc_bias)]
    # the yaw gyro's registers serve the gkf program (a seed build keeps them unused)
    out += [(f"gyro_offset_{g}", _u16(b / GYRO_OFFSET_LSB_COUNTS))
            for g, b in zip(("pitch", "roll", "yaw"), cal.gyro_bias)]
    out += [(f"acc_scale_{a}", 0) for a in ("ax", "ay", "az")]
    gyro = _u16(1 / (cal.gyro_counts_per_rad_s * 2 * math.pi) / GYRO_SCALE_LSB_TURN_S)
    out += [(f"gyro_scale_{g}", 0 if abs(gyro - GYRO_SCALE_DEFAULT) <= 1 else gyro)
            for g in ("pitch", "roll", "yaw")]
    return out


def send_calibration(port, writes, timeout=1.0, clock=time.monotonic):
    """Send each (register name, value) and wait up to `timeout` s for its acknowledgement;
    NoAcknowledgement when one does not come. Returns the number of registers written."""
    try:
        port.reset_input_buffer()       # an old acknowledgement must not count
    except (AttributeError, OSError):
        pass
    dec = StreamDecoder()
    for name, value in writes:
        serial_io.send(port, encode_calibration(REG[name], value))
        deadline = clock() + timeout
        while not any(isinstance(f, Attitude) and f.status & STATUS_CALIB_WRITTEN
                      for f in dec.feed(serial_io.read_some(port))):
            if clock() > deadline:
                raise NoAcknowledgement(
                    f"no acknowledgement of {name} within {timeout:g} s on {port.name}: is it "
                    f"a --kalman FPGA build with the IMU streaming?")
    return len(writes)
