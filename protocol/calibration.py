"""Calibration command (PC -> FPGA, `--kalman` builds): writes one register of the Kalman datapath.

    byte    value
    0       '!' (0x21)                       CAL_START
    1..8    eight nibble characters 0x40 + n ('@' = 0 ... 'O' = 15), most significant first:
            register address (2 nibbles), value (4 nibbles, 16 bits), CRC-8 (2 nibbles)
The CRC-8 (poly 0x07, init 0x00, no reflection: CRC-8/SMBUS) covers address, value high byte,
value low byte. Every byte of a command lies outside the IMU's stock keys ('#', space, '%'-'-',
menu digits and letters) and the configuration bytes 0x10-0x1F, so the relay forwards it to the
IMU unchanged and the stock firmware ignores it. See docs/protocol.md.
"""
from .wire import FrameError

__all__ = [
    "CAL_START", "CAL_NIBBLE_BASE", "CAL_LEN", "crc8", "encode_calibration",
    "decode_calibration", "REGISTERS", "REG", "N_REGISTERS", "REG_RESET",
    "ACC_OFFSET_LSB_COUNTS", "ACC_SCALE_LSB_G", "GYRO_OFFSET_LSB_COUNTS",
    "GYRO_SCALE_LSB_TURN_S", "ACC_MIN_LSB_G",
]

CAL_START = 0x21              # '!'
CAL_NIBBLE_BASE = 0x40        # '@'
CAL_LEN = 9

# register LSBs (units of the 16-bit value)
ACC_OFFSET_LSB_COUNTS = 2.0 ** -6     # zero-g offsets, Q10.6 ADC counts
ACC_SCALE_LSB_G = 2.0 ** -21          # g per count; 0 selects the default of the sensitivity
GYRO_OFFSET_LSB_COUNTS = 2.0 ** -6    # zero-rate offsets, Q10.6 ADC counts
GYRO_SCALE_LSB_TURN_S = 2.0 ** -24    # turns/s per count; 0 selects the LISY300AL default
ACC_MIN_LSB_G = 2.0 ** -12            # |a| below this: no accelerometer angle (degenerate)

# name, address, reset value. Offsets reset to mid-scale (512 counts: Vref/2).
REGISTERS = (
    ("acc_offset_ax", 0, 512 << 6), ("acc_offset_ay", 1, 512 << 6), ("acc_offset_az", 2, 512 << 6),
    ("acc_scale_ax", 3, 0), ("acc_scale_ay", 4, 0), ("acc_scale_az", 5, 0),
    ("gyro_offset_pitch", 6, 512 << 6), ("gyro_offset_roll", 7, 512 << 6),
    ("gyro_scale_pitch", 8, 0), ("gyro_scale_roll", 9, 0),
    ("acc_min", 10, 256),
    # the yaw gyro: only the gkf program uses it (its bias and tilt coupling when tilted)
    ("gyro_offset_yaw", 11, 512 << 6), ("gyro_scale_yaw", 12, 0),
)
REG = {name: addr for name, addr, _ in REGISTERS}
REG_RESET = {addr: reset for _, addr, reset in REGISTERS}
N_REGISTERS = len(REGISTERS)


def crc8(data, crc=0):
    """CRC-8/SMBUS: poly 0x07, init 0x00, no reflection, no final XOR."""
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def encode_calibration(addr, value):
    """The 9 command bytes that write `value` (0..65535) to register `addr` (0..255)."""
    if isinstance(addr, str):
        if addr not in REG:
            raise ValueError(f"unknown calibration register {addr!r}; known: {', '.join(REG)}")
        addr = REG[addr]
    if not (0 <= addr <= 0xFF and 0 <= value <= 0xFFFF):
        raise ValueError("calibration address is 0..255 and value 0..65535")
    body = bytes((addr, value >> 8, value & 0xFF))
    word = int.from_bytes(body + bytes((crc8(body),)), "big")
    return bytes((CAL_START,)) + bytes(CAL_NIBBLE_BASE | (word >> (28 - 4 * i)) & 0xF
                                       for i in range(8))


def decode_calibration(cmd):
    """(addr, value) of one 9-byte command, or raise FrameError."""
    cmd = bytes(cmd)
    if len(cmd) != CAL_LEN or cmd[0] != CAL_START:
        raise FrameError("not a 9-byte '!' calibration command")
    if any(b & 0xF0 != CAL_NIBBLE_BASE for b in cmd[1:]):
        raise FrameError("calibration command holds a byte outside '@'..'O'")
    word = 0
    for b in cmd[1:]:
        word = word << 4 | (b & 0xF)
    body = word.to_bytes(4, "big")
    if crc8(body[:3]) != body[3]:
        raise FrameError("calibration command CRC mismatch")
    return body[0], body[1] << 8 | body[2]
