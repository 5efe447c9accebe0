"""The Verilator board library's cycle skipping (sim/verilator_board.cpp) changes nothing: the
same scenario run with skipping and with every clock cycle evaluated gives the same PC bytes
at the same picoseconds, the same imu_tx edges, status-port log, counters and LEDs, and the
same report. Real 100 MHz clock (where the skipping matters), 0.12 s with a fault mix that
puts glitches, flips, a burst and an unplug on the IMU line, a scaled clock, and the relay
with the Kalman datapath."""
import pytest

from gateware.config import RelayConfig
from sim.backends import Scenario, finish
from sim.native_board import run_native

pytestmark = pytest.mark.verilator

FAULTS = ("flips:rate=2e-4;glitch:every=0.013,len=0.4;burst:at=0.061,len=0.002;"
          "unplug:at=0.09,for=0.004,level=low")
TIMING = {"wall_s", "cycles_per_s", "loop_cpu_s", "model_cpu_s", "model_cycles_evaluated",
          "model_cycles_skipped"}


def _raw(out):
    pc = out["pc_rx"]
    return {"pc": (bytes(pc.data), list(pc.t_start), list(pc.t_done), bytes(pc.framing_error)),
            "imu_tx": out["imu_tx_edges"], "status": out["status"], "counters": out["counters"],
            "led": out["led"], "end_ps": out["end_ps"], "imu_bytes": out["imu_bytes"]}


def _both(sc):
    fast, slow = run_native(sc), run_native(sc, skip=False)
    assert _raw(fast) == _raw(slow)
    a, b = finish(fast, "verilator")[0], finish(slow, "verilator")[0]
    assert {k: v for k, v in a.items() if k not in TIMING} == \
        {k: v for k, v in b.items() if k not in TIMING}
    assert b["model_cycles_skipped"] == 0
    return a


@pytest.mark.parametrize("faults", [None, FAULTS])
def test_skipping_changes_nothing_at_100_mhz(faults):
    s = _both(Scenario(seconds=0.12, imu_boot_s=0.02, faults=faults))
    assert s["frames_sent"] >= 25 and s["unaccounted"] == 0
    # the skipping was exercised: most cycles were not evaluated
    assert s["model_cycles_skipped"] > 4 * s["model_cycles_evaluated"]
    if faults:
        assert sum(s["dropped"].values()) + s["frames_corrupted"] > 0


def test_skipping_changes_nothing_at_a_scaled_clock():
    s = _both(Scenario(seconds=0.12, imu_boot_s=0.02, press_s=0.002, hold_s=0.006,
                       relay=RelayConfig(clk_freq=16 * 115200, debounce_ms=2)))
    assert s["frames_lost"] == 0 and s["model_cycles_skipped"] > s["model_cycles_evaluated"]


def test_skipping_changes_nothing_with_the_kalman_datapath():
    s = _both(Scenario(seconds=0.1, imu_boot_s=0.02, relay=RelayConfig(kalman=True)))
    assert s["frames_sent"] >= 15 and s["frames_lost"] == 0 and s["fpga_vs_model_mismatches"] == 0
