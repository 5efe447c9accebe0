"""Faults on the simulated IMU line (sim/faults.py) and the fate of every frame
(sim/accounting.py): one short board run per fault kind on Verilator (relay clock 16 x baud,
0.3 s), one on Amaranth, the SPEC parser and its one-line errors."""
from fractions import Fraction

import pytest

from gateware.config import RelayConfig
from sim.backends import Scenario, run_backend
from sim.faults import KINDS, FaultPlan, FaultSpecError, FaultyLine, parse

RELAY = RelayConfig(clk_freq=16 * 115200, debounce_ms=2)
BASE = dict(motion="pitch-swing", seconds=0.3, rate=300, imu_boot_s=0.02, press_s=0.002,
            hold_s=0.006)


def run(faults, backend="verilator", relay=RELAY, **kw):
    s, _ = run_backend(backend, Scenario(relay=relay, faults=faults, **{**BASE, **kw}))
    # every frame has one fate, and the fates add up
    assert s["unaccounted"] == 0 and s["duplicated"] == 0
    assert (s["frames_delivered"] + s["frames_corrupted"] + sum(s["dropped"].values())
            == s["frames_sent"])
    assert not s["status_wrapped"]
    return s


def test_parse_defaults_and_values():
    items = parse("flips; glitch:every=0.2 ;unplug:level=high,for=0.1")
    assert items == [("flips", {"rate": 1e-4}), ("glitch", {"every": 0.2, "len": 0.25}),
                     ("unplug", {"at": 1.0, "for": 0.1, "level": "high"})]
    assert set(KINDS) == {"flips", "glitch", "burst", "unplug", "drift", "pc-baud"}


@pytest.mark.parametrize("spec, words", [
    ("", "empty"), ("zap", "unknown fault kind"), ("flips:rate", "KEY=VALUE"),
    ("flips:rate=x", "not a number"), ("flips:rate=0", "(0, 0.5]"),
    ("glitch:size=1", "unknown key"), ("unplug:level=mid", "low or high"),
    ("drift:from=0.5", "between -0.1 and 0.1"), ("pc-baud:baud=10", "between 300"),
    ("flips:rate=nan", "finite"), ("drift;drift", "once")])
def test_parse_errors_are_one_line(spec, words):
    with pytest.raises(FaultSpecError) as e:
        parse(spec)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_cli_bad_spec_exit_2(capsys):
    from sim.board import main
    with pytest.raises(SystemExit) as e:
        main(["--faults", "flips:rate=2"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "rate must be in (0, 0.5]" in err[0]


def test_line_is_deterministic_and_independent_of_steps():
    """The same seed gives the same faulty line however the run is cut into windows."""
    class Imu:
        baud = Fraction(10**7, 88)
    sc = Scenario(seconds=0.05)
    spec = "flips:rate=1e-3;glitch:every=0.005,len=0.5;burst:at=0.02,len=0.001"
    clean = [(Fraction(k, 5000), k % 2 ^ 1) for k in range(1, 250)]

    def faulty(every, seed=3):
        line = FaultyLine(FaultPlan(spec, seed), sc, Imu())
        out = []
        for i, tr in enumerate(clean):
            line.feed([tr])
            if i % every == 0:
                out += line.emit(int(tr[0] * 10**12))
        return out + line.emit(None)
    a = faulty(3)
    assert a == faulty(11) == faulty(1)
    assert len(a) > len(clean) and a != faulty(3, seed=4)


def test_flips():
    s = run("flips:rate=2e-4")
    assert s["faults"]["counts"]["flips"] >= 3
    assert s["frames_delivered"] < s["frames_sent"] or s["frames_corrupted"]
    assert s["resync"]["max_frames"] <= 1


def test_glitch():
    s = run("glitch:every=0.02,len=0.5")
    assert s["faults"]["counts"]["glitch"] >= 10
    assert s["relay_status"]["framer_bad"] + s["relay_status"]["framer_resyncs"] > 1
    assert s["resync"]["max_frames"] <= 1 and s["resync"]["faults"] >= 10


def test_burst():
    s = run("burst:at=0.1,len=0.005")
    assert s["dropped"]["imu_wire"] >= 1 and s["relay_status"]["imu_framing_errors"] >= 1
    assert s["resync"] == {"faults": 1, "max_frames": 0, "over_one": 0, "unmeasured": 0}


@pytest.mark.parametrize("level", ["low", "high"])
def test_unplug(level):
    s = run(f"unplug:at=0.1013,for=0.02,level={level}")     # 0.1013 s: mid-frame
    lost = sum(s["dropped"].values())
    assert 6 <= lost <= 8                                  # 20 ms at 300 Hz, plus the cut ones
    assert s["dropped"]["counter_gap"] >= 4                # silent frames: the PC's gap count
    assert s["dropped"]["framer"] >= 1                     # the frames cut at either end
    if level == "low":
        # the character cut by the break ends in a framing error; the receiver then waits for
        # the line to go idle, so the rest of the break is no second event
        assert s["relay_status"]["imu_framing_errors"] == 1
    assert s["resync"]["max_frames"] <= 1


def test_unplug_longer_than_the_match_window():
    """An IMU unplugged for 0.5 s (150 frames, more than accounting's NEAR_WINDOW) is found
    again: every frame after the gap delivered, none phantom (the hour-long soak's first run
    matched nothing after its 0.5 s unplug)."""
    from sim.accounting import NEAR_WINDOW
    s = run("unplug:at=0.2013,for=0.5,level=high", seconds=0.9)
    lost = s["frames_sent"] - s["frames_delivered"]
    assert NEAR_WINDOW < 150 <= lost <= 152 and s["phantom"] == 0    # 150 silent, <= 2 cut
    assert s["dropped"]["counter_gap"] >= 148 and s["frames_delivered"] >= 110


def test_resync_not_judged_once_framer_good_saturated():
    """After framer_good holds 0xFFFF the framer's good frames are invisible: faults after
    that are `unmeasured`, not resync failures; those before are judged as usual."""
    from gateware.layouts import STATUS_BITS, STATUS_COUNTERS
    from sim.accounting import _resync, _saturated_at
    shift = STATUS_BITS * STATUS_COUNTERS.index("framer_good")
    log = [(100 * k, k << shift) for k in range(1, 5)] + [(1000, 0xFFFF << shift)]
    assert _saturated_at(log, "framer_good") == 1000 and _saturated_at(log, "fifo_lost") is None
    sent = [(100 * k - 50, 100 * k - 10, b"") for k in range(1, 12)]
    r = _resync(sent, None, [(t, 1 << STATUS_COUNTERS.index("framer_good")) for t, _ in log[:4]],
                [("glitch", 10, 45), ("glitch", 1010, 1020)], 1, blind_from=1000)
    assert r == {"faults": 1, "max_frames": 0, "over_one": 0, "unmeasured": 1}


def test_drift():
    s = run("drift:from=-0.02,to=0.02")
    assert s["frames_sent"] >= 80 and s["frames_delivered"] == s["frames_sent"]


def test_pc_baud_fifo_overflow():
    """A 38 400 baud PC link cannot carry 300 frames/s (48 000 bit/s): the FIFO drops."""
    s = run("pc-baud:baud=38400", relay=RELAY.replace(pc_baud=38400))
    assert s["dropped"]["fifo"] >= s["frames_sent"] // 2
    assert s["relay_status"]["fifo_lost"] >= s["dropped"]["fifo"]
    assert s["frames_delivered"] >= 10


def test_amaranth_backend_same_fates():
    """Faults act the same on the Python simulator: same PC bytes, same fates."""
    kw = dict(seconds=0.035)
    ref = run("flips:rate=1e-3;glitch:every=0.01,len=0.5", **kw)
    s = run("flips:rate=1e-3;glitch:every=0.01,len=0.5", backend="amaranth", **kw)
    for k in ("pc_bytes", "frames_delivered", "dropped", "relay_status", "faults"):
        assert s[k] == ref[k], k


def test_soak_short():
    """The soak's fault mix (bench/soak.py) compressed into 1.5 s."""
    from bench.soak import REALISTIC, _scaled
    s = run(_scaled(REALISTIC.replace("1e-7", "1e-5"), 1.5 / 3600), seconds=1.5)
    assert s["frames_sent"] >= 440 and s["dropped"]["counter_gap"] + s["dropped"]["framer"] >= 1
