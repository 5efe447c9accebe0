import math

import pytest
from hypothesis import given, strategies as st

from protocol import COUNTER_MODULO, FrameError
from protocol.attitude import (ANGLE_LSB_RAD, ATT_END, ATT_LEN, ATT_START, Attitude,
                               crc16_ccitt, decode_attitude, encode_attitude)

i16 = st.integers(-32768, 32767)
attitudes = st.builds(Attitude, st.integers(0, COUNTER_MODULO - 1), i16, i16, i16, i16,
                      st.integers(0, 255))


def test_crc_check_vector():
    assert crc16_ccitt(b"123456789") == 0x29B1      # CRC-16/CCITT-FALSE check value
    assert crc16_ccitt(b"") == 0xFFFF


@given(attitudes)
def test_round_trip(att):
    f = encode_attitude(att)
    assert len(f) == ATT_LEN and f[0] == ATT_START and f[-1] == ATT_END
    assert int.from_bytes(f[12:14], "big") == crc16_ccitt(f[1:12])
    assert decode_attitude(f) == att


@given(attitudes, st.integers(1, 13), st.integers(0, 7))
def test_any_single_bit_flip_is_caught(att, byte, bit):
    f = bytearray(encode_attitude(att))
    f[byte] ^= 1 << bit
    with pytest.raises(FrameError):
        decode_attitude(bytes(f))


@given(attitudes, st.integers(0, ATT_LEN - 1))
def test_truncated_or_framed_wrong(att, cut):
    f = encode_attitude(att)
    with pytest.raises(FrameError):
        decode_attitude(f[:cut])
    with pytest.raises(FrameError):
        decode_attitude(b"\x00" + f[1:])
    with pytest.raises(FrameError):
        decode_attitude(f[:-1] + b"\x00")


def test_counter_bit15_rejected_even_with_good_crc():
    body = (0x8000).to_bytes(2, "big") + bytes(9)
    f = bytes([ATT_START]) + body + crc16_ccitt(body).to_bytes(2, "big") + bytes([ATT_END])
    with pytest.raises(FrameError, match="bit 15"):
        decode_attitude(f)


@pytest.mark.parametrize("att", [Attitude(COUNTER_MODULO, 0, 0, 0, 0, 0),
                                 Attitude(0, 32768, 0, 0, 0, 0), Attitude(0, 0, -32769, 0, 0, 0),
                                 Attitude(0, 0, 0, 0, 0, 256)])
def test_encode_rejects_out_of_range(att):
    with pytest.raises(FrameError):
        encode_attitude(att)


def test_units():
    att = Attitude(0, 16384, -8192, 0, 0, 0)
    assert att.pitch_rad == pytest.approx(math.pi / 2) and att.roll_rad == pytest.approx(-math.pi / 4)
    assert ANGLE_LSB_RAD * 65536 == pytest.approx(2 * math.pi)


def test_program_bits_name_the_datapath_program():
    from protocol.attitude import (PROGRAMS, STATUS_CALIB_WRITTEN, STATUS_PROGRAM_MASK,
                                   program_of, program_status)
    for name in PROGRAMS:
        st = program_status(name) | STATUS_CALIB_WRITTEN
        assert program_of(st) == name and st & ~STATUS_PROGRAM_MASK == STATUS_CALIB_WRITTEN
    assert program_of(0) == "seed" and program_of(3 << 5) == "program 3"
    frame = encode_attitude(Attitude(7, 1, 2, 3, 4, program_status("gkf")))
    assert decode_attitude(frame).program == "gkf"
