"""RelayConfig: every relay option, validated once, with a stable key."""
import argparse
import dataclasses

import pytest

from gateware.config import FLAGS, ConfigError, RelayConfig


def test_defaults_are_the_documented_relay():
    c = RelayConfig()
    assert c.as_dict() == {"clk_freq": 100e6, "imu_baud": 115200, "pc_baud": 115200,
                           "debounce_ms": 10, "fifo_depth": 64, "cmd_fifo_depth": 16,
                           "kalman": False, "max_frame_rate": 300}
    assert c.warnings() == []


def test_frozen_and_replace_revalidates():
    c = RelayConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.fifo_depth = 8
    assert c.replace(fifo_depth=8).fifo_depth == 8
    with pytest.raises(ConfigError, match="--fifo-depth"):
        c.replace(fifo_depth=0)


def test_key_is_canonical_and_tells_every_field_apart():
    assert RelayConfig(debounce_ms=10).key == RelayConfig(debounce_ms=10.0).key
    assert RelayConfig(pc_baud=115200).key == RelayConfig().key
    assert len(RelayConfig().key) == 12 and RelayConfig().key == RelayConfig().key
    others = [RelayConfig(clk_freq=50e6), RelayConfig(imu_baud=57600),
              RelayConfig(pc_baud=230400), RelayConfig(debounce_ms=5),
              RelayConfig(fifo_depth=128), RelayConfig(cmd_fifo_depth=8),
              RelayConfig(kalman=True), RelayConfig(max_frame_rate=200)]
    keys = {c.key for c in others} | {RelayConfig().key}
    assert len(keys) == len(others) + 1


@pytest.mark.parametrize("field, value", [
    ("clk_freq", True), ("clk_freq", "100e6"), ("clk_freq", float("nan")), ("clk_freq", 1e10),
    ("imu_baud", 0), ("imu_baud", 7e6), ("pc_baud", float("inf")), ("pc_baud", -1),
    ("debounce_ms", 0), ("debounce_ms", 1e15), ("debounce_ms", 1e-9),
    ("fifo_depth", 0), ("fifo_depth", 2**31), ("fifo_depth", 10**20), ("fifo_depth", 64.0),
    ("fifo_depth", True), ("cmd_fifo_depth", 8193), ("kalman", 1), ("kalman", "yes"),
    ("max_frame_rate", 0), ("max_frame_rate", 1e15),
])
def test_bad_value_names_its_flag_in_one_line(field, value):
    with pytest.raises(ConfigError) as e:
        RelayConfig(**{field: value})
    msg = str(e.value)
    assert FLAGS[field] in msg and "\n" not in msg
    assert field not in msg.replace(FLAGS[field], "")      # the flag, not the field name


def test_oversampling_bound_is_exact():
    RelayConfig(clk_freq=16 * 115200)
    with pytest.raises(ConfigError, match="--imu-baud .* 16 clocks per bit"):
        RelayConfig(clk_freq=16 * 115200 - 1)


def test_kalman_fit_is_checked_only_with_the_datapath():
    RelayConfig(pc_baud=20000)                         # legal, lossy: a warning
    from gateware.config import IMU_BAUD_MARGIN, kalman_cycles_per_sample
    from protocol import FRAME_LEN
    from protocol.attitude import ATT_LEN
    c = RelayConfig()
    spare = (1 / c.max_frame_rate - FRAME_LEN * 10 / (c.imu_baud * IMU_BAUD_MARGIN)
             - kalman_cycles_per_sample() / c.clk_freq)
    need = ATT_LEN * 10 / spare              # 78348 with the compiled 156 clocks per sample
    with pytest.raises(ConfigError, match=f"--pc-baud 20000.*at least {need:.0f}"):
        RelayConfig(pc_baud=20000, kalman=True)


def test_warnings_for_legal_but_lossy_configurations():
    slow = RelayConfig(pc_baud=9600)
    assert len(slow.warnings()) == 1 and "--pc-baud 9600" in slow.warnings()[0]
    assert "48000" in slow.warnings()[0]              # 300 frames/s x 16 bytes x 10 bits
    assert RelayConfig(pc_baud=48000).warnings() == []
    assert RelayConfig(pc_baud=9600, max_frame_rate=50).warnings() == []   # 8000 bits/s
    # slower PC line: a frame leaves 9 bytes behind in the FIFO
    assert RelayConfig(pc_baud=57600, fifo_depth=16).warnings() == []
    short = RelayConfig(pc_baud=57600, fifo_depth=4).warnings()
    assert len(short) == 1 and "--fifo-depth 4" in short[0]


def test_arguments_round_trip():
    p = argparse.ArgumentParser()
    RelayConfig.add_arguments(p)
    args = p.parse_args(["--clk-freq", "48e6", "--fifo-depth", "0x80", "--kalman"])
    assert RelayConfig.given(args) == ["--clk-freq", "--fifo-depth", "--kalman"]
    c = RelayConfig.from_args(args, clk_freq=12e6, pc_baud=230400)
    assert c == RelayConfig(clk_freq=48e6, pc_baud=230400, fifo_depth=128, kalman=True)
    assert RelayConfig.from_args(p.parse_args([])) == RelayConfig()
    for flag in FLAGS.values():
        assert flag in p.format_help()
