"""Board-run backends side by side: simulated clock cycles per second of wall time.

    .venv/bin/python -m bench.backends [--seconds 0.2] [--real-seconds 10] [--skip-real]
        [--backends amaranth,icarus,verilator,verilator-cocotb] [--real-backends verilator]

1. The same scenario on Amaranth, Icarus, Verilator (the native library) and Verilator under
   cocotb (verilator-cocotb, the previous path): pitch swing, 300 Hz frames, the relay
   clocked at 16 x 115 200 Hz (the Amaranth backend's default), `--seconds` simulated.
2. The real board on Verilator: 100 MHz clock, 300 Hz, `--real-seconds` simulated (the
   target: 10 s in <= 30 s wall), on each of `--real-backends` (`verilator-noskip`: the
   native library evaluating every clock cycle, as before its cycle skipping).
Wall time is the co-simulation loop only (simulator start-up and model builds excluded; the
"total" column includes start-up). Every run must lose no frame; the table says so.
"""
import argparse
import os
import time


from gateware.config import RelayConfig
from sim.backends import Scenario, run_backend

COMMON = dict(motion="pitch-swing", rate=300, relay=RelayConfig(clk_freq=16 * 115200),
              imu_boot_s=0.02)
BACKENDS = ("amaranth", "icarus", "verilator", "verilator-cocotb")


def _cpu():
    """CPU seconds of this process and its finished children (the cocotb simulators)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def run(backend, **kw):
    sc = Scenario(**kw)
    if backend.startswith("verilator") and backend != "verilator-cocotb":
        from sim.runner import native_board
        native_board(sc.relay)                          # build outside the timing
    elif backend != "amaranth":
        from sim.backends_cocotb import prepare
        prepare(backend.split("-")[0], sc.relay, board=True)
    t0, c0 = time.perf_counter(), _cpu()
    if backend == "verilator-noskip":
        from sim.backends import finish
        from sim.native_board import run_native
        s, _ = finish(run_native(sc, skip=False), backend)
    else:
        s, _ = run_backend(backend, sc)
    s["total_wall_s"] = time.perf_counter() - t0
    s["cpu_s"] = _cpu() - c0
    return s


def row(label, s):
    ok = "yes" if s["frames_lost"] == 0 and s["stream_identical"] else "NO"
    return (f"| {label} | {s['clk_freq'] / 1e6:.4g} MHz | {s['sim_seconds']:.3g} s | "
            f"{s['sim_cycles']:,} | {s['wall_s']:.1f} s | {s['total_wall_s']:.1f} s | "
            f"{s['cpu_s']:.1f} s | {s['cycles_per_s']:,.0f} | {s['wakeups']} | "
            f"{s['frames_sent']} / {s['frames_received']} | {ok} | {_evals(s)} |")


def _evals(s):
    if s.get("model_cycles_evaluated") is None:
        return "-"
    return f"{s['model_cycles_evaluated']:,} / {s['model_cycles_skipped']:,}"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=0.2)
    p.add_argument("--real-seconds", type=float, default=10.0)
    p.add_argument("--skip-real", action="store_true")
    p.add_argument("--backends", default=",".join(BACKENDS))
    p.add_argument("--real-backends", default="verilator")
    args = p.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.1f} at the start")
    print("| backend | relay clock | simulated | cycles | wall (loop) | wall (total) | CPU | "
          "cycles/s (loop) | Python wake-ups | frames sent / received | none lost | "
          "clock edges evaluated / skipped |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for backend in filter(None, args.backends.split(",")):
        print(row(backend, run(backend, seconds=args.seconds, **COMMON)), flush=True)
    for backend in [] if args.skip_real else args.real_backends.split(","):
        s = run(backend, motion="pitch-swing", rate=300, relay=RelayConfig(clk_freq=100e6),
                seconds=args.real_seconds)
        print(row(f"{backend}, real clock", s), flush=True)
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
