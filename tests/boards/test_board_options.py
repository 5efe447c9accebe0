"""Every board build and report carries every relay option (python -m boards.build).

The relay inside a board's plan must be, module for module, IMURelay(config) of the options
given (tests/verilog_text.py compares the texts, constants included), and each option must
change exactly the modules it parametrises.
"""
import json

import pytest

import boards.build as bb
import boards.synth_report as sr
from gateware.config import RelayConfig
from tests.verilog_text import relay_modules, relay_rtlil, relay_verilog

BOARD_RELAY = "imu_relay_board.relay"
KALMAN_MODULES = {"att_tx", "calib_command", "config_tracker", "kalman", "kalman.cordic",
                  "kalman.div", "pc_merge", "framer"}      # the framer's output is then used, not tied off
OPTIONS = [     # (flags, RelayConfig fields, the relay modules they change)
    (["--imu-baud", "57600"], {"imu_baud": 57600}, {"imu_uart_rx", "imu_uart_tx"}),
    (["--pc-baud", "230400"], {"pc_baud": 230400}, {"pc_uart_rx", "pc_uart_tx"}),
    (["--debounce-ms", "5"], {"debounce_ms": 5}, {"config_button.debounce"}),
    (["--fifo-depth", "256"], {"fifo_depth": 256}, {"fifo"}),
    (["--cmd-fifo-depth", "32"], {"cmd_fifo_depth": 32}, {"cmd_fifo"}),
    (["--max-frame-rate", "250"], {"max_frame_rate": 250}, set()),     # a check, no logic
    (["--kalman"], {"kalman": True}, KALMAN_MODULES),
    (["--kalman", "gkf"], {"kalman": "gkf"}, KALMAN_MODULES),
]


def _plan(tmp_path, board, *flags):
    out = tmp_path / f"{board}{'_'.join(flags)}"
    argv = ["--board", board, "--out", str(out), "--json", *flags]
    if board == "icebreaker":
        argv.append("--plan-only")
    assert bb.main(argv) == 0
    # the XUP-V2P plan carries Verilog for XST, the iCEBreaker's RTLIL for Yosys
    return out, out / ("imu_relay_board.il" if board == "icebreaker" else "imu_relay_board.v")


def _changed(a, b):
    return {k for k in set(a) | set(b) if a.get(k) != b.get(k)}


@pytest.fixture(scope="module")
def xupv2p_default(tmp_path_factory):
    _, v = _plan(tmp_path_factory.mktemp("default"), "xupv2p")
    return relay_modules(v.read_text(), BOARD_RELAY)


@pytest.mark.parametrize("flags, fields, changes", OPTIONS, ids=[" ".join(o[0][:2]) if o[0][-1] == "gkf"
                                                                 else o[0][0] for o in OPTIONS])
def test_xupv2p_plan_honours_option(flags, fields, changes, xupv2p_default, tmp_path, capsys):
    out, v = _plan(tmp_path, "xupv2p", *flags)
    summary = json.loads(capsys.readouterr().out)
    want = RelayConfig(clk_freq=100e6, **fields)
    assert summary["config"] == summary["board"]["config"] == want.as_dict()
    mods = relay_modules(v.read_text(), BOARD_RELAY)
    assert _changed(xupv2p_default, mods) == changes
    if "kalman" in fields:          # the datapath itself, not only its name
        assert mods == relay_modules(relay_verilog(want), "imu_relay")


def test_board_relays_equal_the_relay_alone(tmp_path, capsys):
    """All options at once, on both boards, each at its own oscillator."""
    flags = ["--imu-baud", "57600", "--pc-baud", "230400", "--debounce-ms", "5",
             "--fifo-depth", "256", "--cmd-fifo-depth", "32"]
    fields = dict(imu_baud=57600, pc_baud=230400, debounce_ms=5, fifo_depth=256,
                  cmd_fifo_depth=32)
    for board, clk in (("xupv2p", 100e6), ("icebreaker", 12e6)):
        _, v = _plan(tmp_path, board, *flags)
        capsys.readouterr()
        emit = relay_rtlil if board == "icebreaker" else relay_verilog
        want = relay_modules(emit(RelayConfig(clk_freq=clk, **fields)), "imu_relay")
        assert relay_modules(v.read_text(), BOARD_RELAY) == want, board


def test_icebreaker_plan_carries_the_kalman_datapath(tmp_path, capsys):
    out, v = _plan(tmp_path, "icebreaker", "--kalman")
    assert json.loads(capsys.readouterr().out)["config"]["kalman"] is True
    mods = relay_modules(v.read_text(), BOARD_RELAY)
    assert mods == relay_modules(relay_rtlil(RelayConfig(clk_freq=12e6, kalman=True)),
                                 "imu_relay")
    assert "kalman" in mods and "kalman.cordic" in mods
    assert (out / "imu_relay_board.pcf").is_file()


@pytest.fixture
def yosys_input(monkeypatch):
    """Stand in for Yosys: keep the Verilog that the report would synthesise."""
    seen = []

    def fake(verilog, top, script):
        seen.append(open(verilog).read())
        return {"modules": {top: {"num_cells_by_type": {}}}}
    monkeypatch.setattr(sr, "_yosys", fake)
    return seen


@pytest.mark.parametrize("argv, config", [
    (["--report", "--kalman", "--fifo-depth", "128", "--debounce-ms", "3"],
     RelayConfig(kalman=True, fifo_depth=128, debounce_ms=3)),
    (["--report", "--clk-freq", "48e6", "--imu-baud", "57600"],
     RelayConfig(clk_freq=48e6, imu_baud=57600)),
    (["--board", "icebreaker", "--plan-only", "--report", "--cmd-fifo-depth", "8"],
     RelayConfig(clk_freq=12e6, cmd_fifo_depth=8)),
])
def test_report_synthesises_the_configured_relay(argv, config, yosys_input, tmp_path, capsys):
    argv = [*argv, "--json"] + (["--out", str(tmp_path)] if "--board" in argv else [])
    assert bb.main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["config"] == config.as_dict() and result["key"] == config.key
    assert set(result["report"]) == {"xc2vp", "ice40"}
    assert len(yosys_input) == 4                 # flat and hierarchical, two families
    assert set(yosys_input) == {relay_verilog(config)}


def test_board_refuses_a_clock_it_does_not_have(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        bb.main(["--board", "icebreaker", "--clk-freq", "100e6", "--out", str(tmp_path)])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--clk-freq 1e+08" in err[0] and "1.2e+07 Hz" in err[0]
    assert not any(tmp_path.iterdir())
    assert bb.main(["--board", "icebreaker", "--clk-freq", "12e6", "--plan-only",
                    "--out", str(tmp_path)]) == 0


def test_warning_is_one_line_and_in_json(tmp_path, capsys):
    assert bb.main(["--board", "xupv2p", "--pc-baud", "9600", "--json",
                    "--out", str(tmp_path)]) == 0
    cap = capsys.readouterr()
    warn = [line for line in cap.err.splitlines() if "warning" in line]
    assert len(warn) == 1 and "--pc-baud 9600" in warn[0]
    result = json.loads(cap.out)
    assert result["warnings"] == result["board"]["warnings"] == [warn[0].split("warning: ")[1]]
