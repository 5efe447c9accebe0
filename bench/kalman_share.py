"""The Kalman build's share of the relay on xc2vp (issue 12's size target), in one run.

    python -m bench.kalman_share [--programs seed,gkf] [--out build/kalman_share] [--hier] [--json] [--force]

Emits the relay without the datapath and with each program (gateware.build, default relay
options), runs Yosys `synth_xilinx -flatten -family xc2vp` on each (checking each netlist was
written), and prints LUT4 (LUT1-4 cells), FF, MULT18X18, RAMB16 and MUXF5-8 for each and the
share (with minus without). `--hier` adds the per-module LUT4 of a hierarchical synthesis.
All designs of one call run on the same tree, so their differences are comparable; Abc's
mapping moves single figures by about +-70 LUT4 between nearly equal designs.
"""
import argparse
import json
import pathlib
import re
import subprocess
import sys

from gateware.build import build_top, emit_verilog
from gateware.config import RelayConfig
from protocol.attitude import PROGRAMS

TOP = "imu_relay"


def _yosys(script, log):
    r = subprocess.run(["yosys", "-q", "-p", script], capture_output=True, text=True)
    log.write_text(r.stdout + r.stderr)
    if r.returncode:
        sys.exit(f"error: yosys failed (exit {r.returncode}), see {log}")


def _count(text, pat):
    return sum(int(n) for n in re.findall(rf"^\s+{pat}\s+(\d+)$", text, re.M))


def measure(name, config, out, hier=False):
    v = emit_verilog(build_top(config), str(out / f"{name}.v"))
    stat, net = out / f"{name}.stat", out / f"{name}.json"
    for p in (stat, net):
        p.unlink(missing_ok=True)
    _yosys(f"read_verilog {v}; synth_xilinx -flatten -family xc2vp -top {TOP}; tee -o {stat} stat; "
           f"write_json {net}", out / f"{name}.log")
    if not net.exists() or net.stat().st_size == 0:
        sys.exit(f"error: yosys did not write {net}")
    st = stat.read_text()
    res = {"lut4": _count(st, r"LUT[1-4]"), "ff": _count(st, r"FD\w*"),
           "mult18x18": _count(st, r"MULT18X18\w*"), "ramb16": _count(st, r"RAMB16\w*"),
           "muxf": _count(st, r"MUXF\d")}
    if hier:
        hs = out / f"{name}_hier.stat"
        hs.unlink(missing_ok=True)
        _yosys(f"read_verilog {v}; synth_xilinx -family xc2vp -top {TOP}; tee -o {hs} stat",
               out / f"{name}_hier.log")
        if not hs.exists():
            sys.exit(f"error: yosys did not write {hs}")
        per, mod = {}, None
        for line in hs.read_text().splitlines():
            if line.startswith("=== "):
                mod = line.split()[1]
            elif mod and re.match(r"^\s+LUT[1-4]\s+\d+$", line):
                per[mod] = per.get(mod, 0) + int(line.split()[1])
        res["modules"] = {k: per[k] for k in sorted(per) if k != "design"}
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m bench.kalman_share",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--programs", default="seed,gkf", help="comma-separated datapath programs")
    ap.add_argument("--out", default="build/kalman_share", type=pathlib.Path)
    ap.add_argument("--hier", action="store_true", help="also per-module LUT4 (hierarchical run)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--force", action="store_true", help="replace the files of an earlier run in --out")
    args = ap.parse_args(argv)
    programs = [p for p in args.programs.split(",") if p]
    bad = [p for p in programs if p not in PROGRAMS]
    if bad:
        ap.error(f"--programs: no datapath program {bad[0]!r} (choose from {', '.join(PROGRAMS)})")
    if args.out.exists() and not args.out.is_dir():
        ap.error(f"--out {args.out}: not a directory")
    earlier = [p for n in ["plain", *programs] for p in args.out.glob(f"{n}.*")]
    if earlier and not args.force:
        ap.error(f"--out {args.out} holds an earlier run ({earlier[0].name}); give --force to replace it")
    args.out.mkdir(parents=True, exist_ok=True)
    res = {"plain": measure("plain", RelayConfig(), args.out, args.hier)}
    for p in programs:
        res[p] = measure(p, RelayConfig(kalman=True, kalman_program=p), args.out, args.hier)
    base = res["plain"]
    for p, r in res.items():
        if p != "plain":
            r["share"] = {k: r[k] - base[k] for k in ("lut4", "ff", "mult18x18", "ramb16", "muxf")}
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    for p, r in res.items():
        line = (f"{p:10s} LUT4 {r['lut4']:5d}  FF {r['ff']:5d}  MULT18X18 {r['mult18x18']}  "
                f"RAMB16 {r['ramb16']}  MUXF {r['muxf']}")
        if "share" in r:
            s = r["share"]
            line += (f"   share: LUT4 {s['lut4']}  FF {s['ff']}  MULT18X18 {s['mult18x18']}  "
                     f"RAMB16 {s['ramb16']}")
        print(line)
        for k, n in r.get("modules", {}).items():
            print(f"    {n:5d}  {k}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
