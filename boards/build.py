"""Board builds of the imu_relay, and its synthesis report.

    python -m boards.build --board xupv2p|icebreaker [--out DIR] [--report] [relay options]
    python -m boards.build --report [--clk-freq HZ] [relay options]

* ``build_board("xupv2p", config)`` writes the Xilinx ISE build plan (Verilog, UCF, XST project
  and script, build scripts) for the XUP-V2P without running any vendor tool.
* ``build_board("icebreaker", config)`` builds a real iCE40UP5K bitstream with Yosys,
  nextpnr-ice40 and icepack, and returns utilisation and Fmax parsed from nextpnr's log
  (``plan_only=True``: only write its plan, as for the XUP-V2P).
* ``--report``: boards.synth_report (Yosys resource counts per component).

Every relay option (gateware.config.RelayConfig) goes into every build and report. A board's
relay runs from the board's oscillator: ``--clk-freq`` may only repeat it (for ``--report``
alone it picks the clock, default 100 MHz). Tools are found on PATH or through Amaranth's
variables (YOSYS, NEXTPNR_ICE40, ICEPACK, or AMARANTH_ENV_ICESTORM).
"""
import json
import math
import os
import re
import shutil
import sys
import time
from pathlib import Path

from gateware.config import ConfigError, RelayConfig
from protocol.argtypes import OneLineParser, bounded, with_range
from protocol.outputs import OutputError, check_out_dir

from .synth_report import SynthError, format_report, synth_report

__all__ = ["BOARDS", "BuildError", "platform_for", "board_config", "build_board",
           "parse_nextpnr_log", "make_parser", "main"]

BOARDS = ("xupv2p", "icebreaker")
BOARD_TOP_NAME = "imu_relay_board"
ICE40_TIMING_MHZ = 40.0     # the Fmax target; place and route is constrained to it
ROUTE_SEEDS = (None, 2, 3, 4)   # nextpnr placement seeds tried in turn when the router stalls


class BuildError(RuntimeError):
    """A build step failed or did not write what it should have."""


def platform_for(name):
    if name == "xupv2p":
        from .xupv2p import XUPV2PPlatform
        return XUPV2PPlatform()
    if name == "icebreaker":
        from .icebreaker import ICEBreakerPlatform
        return ICEBreakerPlatform()
    raise ValueError(f"unknown board {name!r}; choose one of {', '.join(BOARDS)}")


def board_config(name, config=None):
    """`config` (default RelayConfig()) on board `name`'s oscillator: a `config` whose clock is
    another one's is a ConfigError, so that no board is built for a clock it does not have."""
    clk = platform_for(name).default_clk_frequency
    if config is None:
        return RelayConfig(clk_freq=clk)
    if config.clk_freq != clk:
        raise ConfigError(f"--clk-freq {config.clk_freq:g}: the {name} relay runs from the "
                          f"board's {clk:g} Hz oscillator")
    return config


def _require_outputs(out_dir, names, since):
    for n in names:
        p = Path(out_dir) / n
        if not p.is_file() or p.stat().st_size == 0 or p.stat().st_mtime < since - 1:
            raise BuildError(f"build did not write {p}")


def build_board(name, config=None, out_dir=None, *, timing_mhz=ICE40_TIMING_MHZ,
                plan_only=False):
    """Build `config` (a RelayConfig on the board's clock, default RelayConfig at that clock)
    for board ``name`` into ``out_dir``; return a summary dict (files, and for a built
    iCEBreaker utilisation and Fmax).

    iCEBreaker: nextpnr is given ``timing_mhz`` as the clock constraint, so that it works
    towards the Fmax target instead of stopping at the board's 12 MHz; ``timing_mhz=None``
    keeps 12 MHz."""
    from .top import BoardTop
    config = board_config(name, config)
    platform = platform_for(name)
    out_dir = Path(out_dir or Path("build") / name)
    out_dir.mkdir(parents=True, exist_ok=True)
    n = BOARD_TOP_NAME
    overrides = {"synth_opts": "-dsp"} if name == "icebreaker" else {}  # multiplier on SB_MAC16
    if name == "icebreaker" and timing_mhz:
        clk = platform.lookup(platform.default_clk)
        overrides["add_constraints"] = f"set_frequency {clk.name}_0__io {float(timing_mhz)}"
        # Missing the target is a measurement, not a failed build (checked below against
        # the board's own clock).
        overrides["nextpnr_opts"] = "--timing-allow-fail"
    start = time.time()
    plan = platform.build(BoardTop(config), name=n, do_build=False, **overrides)
    summary = {"board": name, "out_dir": str(out_dir), "config": config.as_dict(),
               "key": config.key, "warnings": config.warnings()}
    if name == "xupv2p" or plan_only:
        plan.extract(str(out_dir))
        files = sorted(plan.files)
        _require_outputs(out_dir, files, start)
        extra = {"part": platform._part, "toolchain": platform.toolchain} \
            if name == "xupv2p" else {}
        return {**summary, "files": files, **extra}
    _tool_env()
    route_seed = _run_routed(name, config, n, out_dir, overrides, plan)
    files = [f"{n}.json", f"{n}.asc", f"{n}.bin", f"{n}.tim"]
    _require_outputs(out_dir, files, start)
    report = parse_nextpnr_log((out_dir / f"{n}.tim").read_text())
    board_mhz = platform.default_clk_frequency / 1e6
    worst = min(f["fmax_mhz"] for f in report["fmax"].values())
    if worst < board_mhz:
        raise BuildError(f"Fmax {worst:.2f} MHz is below the board clock {board_mhz:g} MHz")
    return {**summary, "files": files, "bitstream": str(out_dir / f"{n}.bin"),
            "board_clock_mhz": board_mhz, "timing_target_mhz": timing_mhz,
            "route_seed": route_seed, **report}


def _run_routed(name, config, n, out_dir, overrides, plan):
    """Run the iCE40 plan; when nextpnr's router stalls (boards.pnr_watch), run it again with
    the next placement seed of ROUTE_SEEDS. Returns the seed that routed (None: nextpnr's
    default)."""
    from .pnr_watch import run_watched
    from .top import BoardTop
    log = out_dir / f"{n}.tim"
    for seed in ROUTE_SEEDS:
        if seed is not None:
            print(f"boards.build: nextpnr's router stalled; placing again with --seed {seed}",
                  file=sys.stderr)
            opts = {**overrides, "nextpnr_opts": f"{overrides.get('nextpnr_opts', '')} --seed {seed}"}
            # a platform prepares one design once: a fresh one for the new plan
            plan = platform_for(name).build(BoardTop(config), name=n, do_build=False, **opts)
        build_dir = plan.extract(str(out_dir))
        log.unlink(missing_ok=True)     # this build's own log, from the stalled run
        status = run_watched(["sh", f"{plan.script}.sh"], build_dir, log)
        if status is None:
            continue
        if status:
            raise BuildError(f"iCE40 build failed (exit {status}); see {out_dir}/{n}.rpt and "
                             f"{out_dir}/{n}.tim")
        return seed
    raise BuildError(f"nextpnr's router stalled with every placement seed tried "
                     f"({', '.join(str(s or 'default') for s in ROUTE_SEEDS)}); see {log}")


def _tool_env():
    """Point Amaranth at the Debian tools unless the user already chose others."""
    for var, tool in (("YOSYS", "yosys"), ("NEXTPNR_ICE40", "nextpnr-ice40"),
                      ("ICEPACK", "icepack")):
        if var not in os.environ and shutil.which(tool) is None:
            raise BuildError(f"{tool} not found: install it with: apt-get install "
                             f"{'fpga-icestorm' if tool == 'icepack' else tool}")


_UTIL_RE = re.compile(r"^Info:\s+(\w+):\s+(\d+)/\s*(\d+)\s+(\d+)%", re.M)
_FMAX_RE = re.compile(r"Max frequency for clock\s+'([^']+)':\s+([\d.]+) MHz "
                      r"\((PASS|FAIL) at ([\d.]+) MHz\)")


def parse_nextpnr_log(text):
    """Utilisation (from the last 'Device utilisation' block) and the post-route Fmax of each
    clock (the last report in the log) from a nextpnr-ice40 log."""
    block = text.rsplit("Device utilisation:", 1)
    if len(block) != 2:
        raise BuildError("nextpnr log has no 'Device utilisation' section")
    util = {}
    for line in block[1].splitlines()[1:]:
        m = _UTIL_RE.match(line)
        if not m:
            break
        util[m[1]] = {"used": int(m[2]), "available": int(m[3])}
    fmax = {}
    for clock, mhz, verdict, target in _FMAX_RE.findall(text):
        fmax[clock] = {"fmax_mhz": float(mhz), "constraint_mhz": float(target),
                       "pass": verdict == "PASS"}
    if not fmax:
        raise BuildError("nextpnr log has no 'Max frequency' line")
    return {"utilisation": util, "fmax": fmax}


TIMING_MHZ = bounded(float, 0, 1000)       # far above what an iCE40 reaches


def make_parser():
    p = OneLineParser(prog="python -m boards.build",
                      description="Board builds and synthesis reports of the imu_relay.")
    p.add_argument("--board", choices=BOARDS,
                   help="xupv2p: write the ISE build plan (no vendor tools run); "
                        "icebreaker: build a bitstream with yosys/nextpnr-ice40/icepack")
    p.add_argument("--report", action="store_true",
                   help="Yosys synthesis report (synth_xilinx -family xc2vp, synth_ice40): "
                        "LUTs, FFs, multipliers, block RAM for the top and each component")
    p.add_argument("--out", metavar="DIR", help="board output directory (default build/BOARD)")
    p.add_argument("--plan-only", action="store_true",
                   help="icebreaker: write the build plan (RTLIL, PCF, Yosys and nextpnr "
                        "scripts) without running the tools")
    p.add_argument("--timing-mhz", metavar="MHZ", type=TIMING_MHZ, default=ICE40_TIMING_MHZ,
                   help=with_range("iCEBreaker: clock constraint given to nextpnr (default 40, "
                                   "the Fmax target; 0 = the board's 12 MHz)", TIMING_MHZ))
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    RelayConfig.add_arguments(
        p, clk_help="relay clock, Hz: --report alone (default 100e6); a board uses its "
                    "oscillator (XUP-V2P 100 MHz, iCEBreaker 12 MHz)")
    return p


def main(argv=None):
    p = make_parser()
    args = p.parse_args(argv)
    if not args.board and not args.report:
        p.error("give --board BOARD and/or --report")
    if not (math.isfinite(args.timing_mhz) and args.timing_mhz >= 0):
        p.error(f"--timing-mhz must be a finite number >= 0, not {args.timing_mhz:g}")
    try:
        board_clock = {"clk_freq": platform_for(args.board).default_clk_frequency} \
            if args.board else {}
        config = RelayConfig.from_args(args, **board_clock)
        if args.board:
            config = board_config(args.board, config)
    except ConfigError as e:
        p.error(str(e))
    if args.board:      # before the elaboration: a wrong --out fails at once (docs/cli.md)
        try:
            check_out_dir(args.out or os.path.join("build", args.board))
        except OutputError as e:
            p.error(str(e))
    for w in config.warnings():
        print(f"{p.prog}: warning: {w}", file=sys.stderr)
    result = {"config": config.as_dict(), "key": config.key, "warnings": config.warnings()}
    try:
        if args.board:
            result["board"] = build_board(args.board, config, args.out,
                                          timing_mhz=args.timing_mhz or None,
                                          plan_only=args.plan_only)
            if not args.json:
                _print_board(result["board"])
        if args.report:
            result["report"] = synth_report(config)
            if not args.json:
                print(format_report(result["report"]))
    except (BuildError, SynthError) as e:
        print(f"{p.prog}: error: {e}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(result))
    return 0


def _print_board(summary):
    print(f"{summary['board']}: wrote {', '.join(summary['files'])} in {summary['out_dir']}")
    if summary.get("route_seed") is not None:
        print(f"  routed with nextpnr --seed {summary['route_seed']} (the default seed stalled)")
    for clk, f in summary.get("fmax", {}).items():
        print(f"  Fmax {clk}: {f['fmax_mhz']:.2f} MHz "
              f"({'PASS' if f['pass'] else 'FAIL'} at {f['constraint_mhz']:.2f} MHz)")
    for cell, u in summary.get("utilisation", {}).items():
        if u["used"]:
            print(f"  {cell}: {u['used']}/{u['available']}")


if __name__ == "__main__":
    sys.exit(main())
