"""Simulated board run: Atomic IMU firmware model -> UART -> imu_relay -> PC byte stream.

The firmware model (sim/imu_model.py) samples a motion through the sensor model
(sim/sensor.py) and talks through bit-level UART lines at its real 113 636 baud (1.4 % slow) to
the imu_relay gateware, which runs on one of these backends (default: the fastest installed):

  verilator  the emitted Verilog Verilated into a shared library (sim/verilator_board.cpp)
             that Python steps from one IMU-line window or imu_tx event to the next; real
             100 MHz clock by default; pc_tx is decoded in C++ and handed over as bytes;
             clock cycles in which nothing but the UARTs' bit clocks move are counted, not
             evaluated (exactly: the same bytes at the same times).
  icarus     cocotb 2 on Icarus Verilog, the emitted Verilog, real 100 MHz clock by default.
  amaranth   Amaranth's Python simulator. It runs some 10^4-10^5 clock cycles a second, so by
             default the relay's clock is scaled down to 16 x the baud (1.8432 MHz at
             115 200 baud); the relay's dividers and the debounce window are computed from that
             clock, so every time in the run (debounce in ms, baud rates, frame rate) stays real.
  verilator-cocotb  the same Verilated model under cocotb 2 (the previous verilator backend,
             kept for comparison; about 3x slower).

A user first presses the configure button (with contact bounce) to send the configuration
byte 0x10 | S<<2 | F from the switches (--sensitivity, --rate); the IMU finishes its 0.4 s
power-up, starts streaming, and the PC stream is decoded with protocol.decode. The report gives
frames sent (by the firmware model), received and lost, the decoder's and the framer's counters.
With --kalman the relay also sends its attitude frames; the report compares them with the
bit-exact model (gateware.kalman_model) of the build's program (--kalman seed|gkf), that
program's float filter on the same counts (seed: the host's "seed" filter; gkf:
sim.gkf_reference) and the motion's ground truth (matched by frame counter).
--faults SPEC damages the IMU's line (sim/faults.py: flips, glitch, burst, unplug, drift,
pc-baud); the report then gives every sent frame's fate (sim/accounting.py): delivered,
corrupted, or dropped with the counter that saw it, and `unaccounted` (must be 0).
Exit status 0 when no frame was lost (with --faults: none unaccounted), the configuration byte
arrived (and, with --kalman, every attitude frame equals the model's), 1 otherwise, 2 on bad
arguments.
"""
import argparse
import json
import sys
import time

from gateware.config import ConfigError, RelayConfig
from protocol.argtypes import OneLineParser, bounded, positive, with_range
from protocol import RATES_HZ, SENSITIVITIES_G
from sim.backends import AMARANTH_CLOCK_X, BACKENDS, Scenario, default_clock, fastest_backend, \
    run_backend
from sim.faults import KINDS, FaultPlan, FaultSpecError, parse as parse_faults

SECONDS = positive(float, maximum=3600)
BOOT_S = bounded(float, 0, 10)
SEED = bounded(int, 0, 2**32 - 1)


def parser():
    from sim.motion import MOTIONS
    p = OneLineParser(prog="python -m sim.board", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--motion", default="pitch-swing", choices=sorted(MOTIONS))
    p.add_argument("--seconds", type=SECONDS, default=5.0,
                   help=with_range("simulated time (default 5)", SECONDS))
    p.add_argument("--rate", type=int, default=300, choices=RATES_HZ, help="frame rate, Hz")
    p.add_argument("--sensitivity", type=float, default=1.5, choices=SENSITIVITIES_G,
                   help="accelerometer range, g")
    p.add_argument("--backend", default=None, choices=BACKENDS,
                   help="simulator of the relay (default: the fastest installed, "
                        f"{' > '.join(BACKENDS[:3])}; verilator-cocotb is the same model "
                        "under cocotb, kept for comparison)")
    p.add_argument("--faults", metavar="SPEC", type=fault_spec,
                   help="faults on the IMU line, KIND[:KEY=VALUE,...] joined by ';': "
                        + "; ".join(f"{k}:" + ",".join(f"{key}={d}" for key, (d, _, _)
                                                        in keys.items())
                                    for k, keys in KINDS.items())
                   + " (see sim/faults.py; seeded by --seed)")
    p.add_argument("--imu", default="model", choices=("model", "avr"),
                   help="the IMU's program: the Python model (sim/imu_model.py) or the real "
                        "firmware (firmware/, its ELF run cycle by cycle in simavr)")
    p.add_argument("--firmware", metavar="ELF",
                   help="with --imu avr: this ELF instead of the one built from firmware/")
    p.add_argument("--imu-boot-s", type=BOOT_S, default=0.4,
                   help=with_range("IMU power-up time before it reads commands (firmware: 0.4 s)",
                                   BOOT_S))
    p.add_argument("--seed", type=SEED, default=0, help=with_range("sensor unit and noise seed", SEED))
    p.add_argument("--json", action="store_true", help="print the report as one JSON object "
                                                       "on the last line")
    p.add_argument("--vcd", metavar="FILE", help="write a waveform (icarus writes FST); "
                   "replaces only an earlier waveform")
    p.add_argument("--save", metavar="FILE",
                   help="keep the PC byte stream as FILE (+ .meta.json, .truth.npz); refused "
                        "when any file of that log (also its .csv) exists")
    p.add_argument("--force", action="store_true",
                   help="replace existing --vcd / --save files, whatever they are")
    RelayConfig.add_arguments(
        p, title="relay options (the IMU model always runs at 10 MHz / 88 = 113 636 baud; "
                 "--imu-baud is the relay's setting)",
        clk_help=f"relay clock in the simulation, Hz (default: 100e6 on icarus and verilator; "
                 f"{AMARANTH_CLOCK_X} x the faster of --pc-baud and --imu-baud on amaranth)")
    return p


def fault_spec(text):
    try:
        parse_faults(text)
    except FaultSpecError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def scenario_from(args):
    """The Scenario the parsed `args` describe; ConfigError on a bad value."""
    if args.backend is None:
        args.backend = fastest_backend()
    relay = RelayConfig.from_args(args, clk_freq=default_clock(args.backend, args.pc_baud,
                                                               args.imu_baud))
    if args.faults:                                   # pc-baud: the relay built for it
        relay = relay.replace(**FaultPlan(args.faults).relay_overrides())
    if args.firmware and args.imu != "avr":
        raise ConfigError("--firmware needs --imu avr")
    if args.imu == "avr":                 # refuse a bad ELF or a missing toolchain up front
        from sim.imu_avr import BadFirmware, build_harness, check_elf, firmware_elf
        try:
            check_elf(args.firmware) if args.firmware else firmware_elf()
        except BadFirmware as e:
            raise ConfigError(str(e)) from None
        build_harness()
    return Scenario(motion=args.motion, seconds=args.seconds, rate=args.rate,
                    sensitivity=args.sensitivity, relay=relay, imu_boot_s=args.imu_boot_s,
                    seed=args.seed, vcd=args.vcd, faults=args.faults, imu=args.imu,
                    firmware=args.firmware)


def save(path, summary, truth, sc, force=False):
    from protocol.log import make_meta, write_log
    meta = make_meta(f"sim.board/{summary['backend']}", rate_hz=sc.rate,
                     sensitivity_g=sc.sensitivity, config_bytes=summary["config_bytes"],
                     motion=sc.motion, seconds=sc.seconds, seed=sc.seed)
    write_log(path, summary["pc_bytes"], meta, truth, force=force)


def report_lines(s, imu="model"):
    fr = s["framer"]
    yield (f"{s['backend']}{' + firmware in simavr' if imu == 'avr' else ''}: "
           f"{s['motion']} {s['seconds']:g} s at {s['rate_hz']} Hz, "
           f"{s['sensitivity_g']:g} g; relay clock {s['clk_freq'] / 1e6:g} MHz, IMU line "
           f"{s['imu_baud_actual']:.0f} baud")
    yield f"  config bytes on imu_tx: {' '.join(f'0x{b:02x}' for b in s['config_bytes']) or 'none'}"
    same = ("+ attitude frames" + (" + status frames" if "stream_identical_without_status" in s
                                    else "") if s.get("kalman")
            else ("+ status frames, IMU bytes " + ("identical" if s["stream_identical_without_status"]
                                                    else "DIFFERENT"))
            if "stream_identical_without_status" in s
            else "identical" if s["stream_identical"] else "DIFFERENT")
    yield (f"  frames sent {s['frames_sent']}, received {s['frames_received']}, "
           f"lost {s['frames_lost']}; bytes {s['bytes_sent']} -> {s['bytes_received']} ({same})")
    yield (f"  framer: good {fr['good_frames']}, bad {fr['bad_frames']}, missing "
           f"{fr['missing']}; decoder: bad {s['decoder']['bad_frames']}, skipped "
           f"{s['decoder']['skipped_bytes']}, missing {s['decoder']['missing']}")
    if s.get("kalman"):
        m, fl = s["pc_merge"], s["fpga_vs_float_max_deg"]
        rms, mx = s["fpga_vs_truth_rms_deg"], s["fpga_vs_truth_max_deg"]
        yield (f"  attitude frames {s['attitude_frames']} (merge: sent {m['att_sent']}, dropped "
               f"{m['att_dropped']}); IMU stream without the relay's frames "
               f"{'identical' if s['stream_identical_without_attitude'] else 'DIFFERENT'}")
        yield (f"  program {s['program']} (frames say: {'+'.join(s['attitude_programs'])}); FPGA "
               f"vs bit-exact model: {s['fpga_vs_model_mismatches']} mismatches; vs float "
               f"{s['program']} filter: max {fl['pitch']} deg pitch, {fl['roll']} deg roll")
        yield (f"  FPGA vs truth: pitch RMS {rms['pitch']} max {mx['pitch']} deg, roll RMS "
               f"{rms['roll']} max {mx['roll']} deg")
    if s["faults"]["spec"]:
        yield "  faults: " + ", ".join(f"{k} x{n}" for k, n in s["faults"]["counts"].items())
    d = s["dropped"]
    yield (f"  fate of the {s['frames_sent']} frames sent: delivered {s['frames_delivered']}, "
           f"corrupted {s['frames_corrupted']}, dropped "
           + (", ".join(f"{k} {v}" for k, v in d.items() if v) or "none")
           + f"; unaccounted {s['unaccounted']}; phantom {s['phantom']}, duplicated "
             f"{s['duplicated']}")
    if s["resync"]["faults"]:
        r = s["resync"]
        yield (f"  framer back in sync after {r['faults']} faults: worst {r['max_frames']} "
               f"clean frames lost after one ({r['over_one']} faults needed more than 1)"
               + (f"; {r['unmeasured']} after framer_good saturated not measured"
                  if r.get("unmeasured") else ""))
    if s.get("telemetry"):
        tm, last = s["telemetry"], s["telemetry"]["last"] or {}
        yield (f"  telemetry: {tm['frames']} status frames on the PC stream; equal to the status "
               f"port {tm['port_agree']} (differ {tm['port_differ']}); framer good = PC decoder's "
               f"frames before it {tm['host_agree']} (differ {tm['host_differ']})")
        if last:
            yield ("  last status frame: " + ", ".join(f"{k} {v}" for k, v in last.items() if v)
                   + f"; PC decoder: bad {s['decoder']['bad_frames']}, missing "
                     f"{s['decoder']['missing']}; accounting: dropped "
                   + (", ".join(f"{k} {v}" for k, v in s["dropped"].items() if v) or "none"))
    st = s["relay_status"]
    yield ("  relay status: " + ", ".join(f"{k} {v}" for k, v in st.items() if v)
           + (f" (saturated: {', '.join(s['status_saturated'])})" if s["status_saturated"]
              else ""))
    if s.get("model_cpu_s") is not None:
        skip = (f"; {s['model_cycles_evaluated']:,} clock edges evaluated, "
                f"{s['model_cycles_skipped']:,} skipped (nothing but bit clocks moving)"
                if s.get("model_cycles_evaluated") is not None else "")
        yield (f"  CPU: {s['loop_cpu_s']:.2f} s in the loop, {s['model_cpu_s']:.2f} s of it in "
               f"the Verilated model{skip}")
    yield (f"  {s['sim_cycles']} cycles in {s['wall_s']:.2f} s wall "
           f"({s['cycles_per_s']:,} cycles/s), {s['wakeups']} testbench wake-ups")


def check_outputs(args):
    """Refuse unwritable or existing outputs before the simulation runs (docs/cli.md)."""
    from protocol.log import check_new_log
    from protocol.outputs import check_output, is_waveform
    if args.save:
        check_new_log(args.save, args.force)
    if args.vcd:
        check_output(args.vcd, args.force, same_kind=is_waveform)


def main(argv=None):
    p = parser()
    args = p.parse_args(argv)
    try:
        check_outputs(args)
        sc = scenario_from(args)
    except (ConfigError, ValueError) as e:      # LogError, OutputError: one line, exit 2
        p.error(str(e))
    except RuntimeError as e:             # the AVR toolchain or simavr missing
        print(f"error: {e}", file=sys.stderr)
        return 1
    warnings = sc.relay.warnings()
    for w in warnings:
        print(f"{p.prog}: warning: {w}", file=sys.stderr)
    try:
        t0 = time.perf_counter()
        summary, truth = run_backend(args.backend, sc)
    except (ValueError, TypeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    summary["total_wall_s"] = round(time.perf_counter() - t0, 3)
    summary["relay"], summary["relay_key"] = sc.relay.as_dict(), sc.relay.key
    summary["warnings"] = warnings
    if args.save:
        try:
            save(args.save, summary, truth, sc, force=args.force)
        except (ValueError, OSError) as e:      # the folder went away during the run
            print(f"error: {e}", file=sys.stderr)
            return 1
        summary["saved"] = args.save
    for line in report_lines(summary, args.imu):
        print(line)
    if args.json:
        print(json.dumps({k: v for k, v in summary.items() if k != "pc_bytes"}))
    ok = summary["expected_config_byte"] in summary["config_bytes"] and (
        summary["frames_lost"] == 0 if not args.faults else summary["unaccounted"] == 0)
    if sc.relay.kalman:
        ok = ok and summary["fpga_vs_model_mismatches"] == 0 and \
            summary["attitude_programs"] in ([], [sc.relay.kalman_program])
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
