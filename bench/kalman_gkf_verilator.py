"""The gkf datapath program's emitted Verilog under Verilator (cocotb), bit-exact to the model.

    python -m bench.kalman_gkf_verilator [--random 2000] [--motion 3000] [--seed 7]

tests.gateware.cocotb_kalman with KALMAN_PROGRAM=gkf: random counts (degenerate and extreme
rows, 5 % gaps, saturating calibration written mid-run) at 300 Hz / 1.5 g, then motion counts
at 200 Hz / 4 g, every result compared with gateware.kalman_model. A bench, not a test: the
Verilator build and ~1100 clocks per sample take minutes (the default test run has the
Amaranth form, tests/gateware/test_kalman_gkf.py). Exit 0 when every result matched.
"""
import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def run(n_random, n_motion, seed):
    from gateware.kalman import KalmanDatapath
    from gateware.kalman_gkf import GKF
    from sim import runner

    runner.simulator_env("verilator")
    build = ROOT / "build" / "sim_kalman_gkf_verilator"
    t0 = time.perf_counter()
    src = runner.emit_verilog(KalmanDatapath(GKF), build / "kalman_datapath.v", "kalman_datapath")
    model = runner.build("verilator", [src], build, toplevel="kalman_datapath")
    t1 = time.perf_counter()
    total, failed = runner.run(model, "verilator", "tests.gateware.cocotb_kalman", build,
                               toplevel="kalman_datapath",
                               extra_env={"KALMAN_RANDOM": str(n_random),
                                          "KALMAN_MOTION": str(n_motion),
                                          "KALMAN_SEED": str(seed), "KALMAN_PROGRAM": "gkf"})
    return total, failed, t1 - t0, time.perf_counter() - t1


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--random", type=int, default=2000)
    ap.add_argument("--motion", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=7)
    a = ap.parse_args(argv)
    if a.random < 1 or a.motion < 1:
        ap.error("--random and --motion must be >= 1")
    from sim import runner
    try:
        total, failed, tb, tr = run(a.random, a.motion, a.seed)
    except runner.VerilatorMissing as e:
        print(f"kalman_gkf_verilator: {e}", file=sys.stderr)
        return 1
    ok = total == 1 and failed == 0
    print(f"gkf on Verilator: {a.random} random + {a.motion} motion samples, seed {a.seed}: "
          f"{'bit-exact' if ok else 'MISMATCH'} (build {tb:.0f} s, run {tr:.0f} s)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
