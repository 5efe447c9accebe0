"""Emit the `imu_relay` top as Verilog.

    python -m gateware.build --emit-verilog [--out DIR] [relay options] [--json]

The relay options are gateware.config.RelayConfig's (`--help` lists them with their ranges).
Board builds and synthesis reports are `python -m boards.build` (boards/ sits above gateware).
"""
import json
import os
import sys

from amaranth.back import verilog

from protocol.argtypes import OneLineParser
from protocol.outputs import OutputError, check_out_dir, check_output, is_generated_verilog

from .config import ConfigError, RelayConfig

__all__ = ["TOP_NAME", "make_parser", "build_top", "emit_verilog", "main"]

TOP_NAME = "imu_relay"
MOVED = {"--board": "python -m boards.build --board xupv2p|icebreaker",
         "--report": "python -m boards.build --report"}


def make_parser():
    p = OneLineParser(
        prog="python -m gateware.build",
        description="Build the imu_relay gateware (Atomic IMU <-> FPGA <-> PC relay). "
                    "The Verilog module has ports clk, rst (active-high, synchronous), "
                    "imu_rx, imu_tx, pc_rx, pc_tx, sw[3:0], btn, led[7:0].")
    p.add_argument("--emit-verilog", action="store_true",
                   help="write DIR/imu_relay.v (Verilog-2005, for any vendor flow)")
    p.add_argument("--out", metavar="DIR", default="build",
                   help="output directory, created if missing (default: build)")
    p.add_argument("--force", action="store_true",
                   help="replace DIR/imu_relay.v even if it is not a generated Verilog file")
    p.add_argument("--json", action="store_true",
                   help="print the file, the configuration, its key and any warnings as JSON")
    RelayConfig.add_arguments(
        p, clk_help="clock frequency in Hz (default: 100e6, the XUP-V2P oscillator)")
    for flag in MOVED:          # moved: a one-line pointer instead of "unrecognized arguments"
        p.add_argument(flag, nargs="?", const=True, default=None, help=f"moved to {MOVED[flag]}")
    return p


def build_top(config):
    """The top-level elaboratable for `config` (a RelayConfig)."""
    from .relay import IMURelay
    return IMURelay(config)


def emit_verilog(top, path, name=TOP_NAME):
    """Write `top` as Verilog module `name` to `path`; returns the path."""
    text = verilog.convert(top, name=name)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        f.write(text)
    return path


def main(argv=None):
    parser = make_parser()
    args = parser.parse_args(argv)
    for flag, command in MOVED.items():
        if getattr(args, flag[2:]) is not None:
            parser.error(f"{flag} moved: run {command}")
    if not args.emit_verilog:
        parser.error("nothing to do: give --emit-verilog (board builds: python -m boards.build)")
    try:
        config = RelayConfig.from_args(args)
    except ConfigError as e:
        parser.error(str(e))
    path = os.path.join(args.out, f"{TOP_NAME}.v")
    try:                # before the elaboration: a wrong --out fails at once (docs/cli.md)
        check_out_dir(args.out)
        if os.path.isdir(args.out):
            check_output(path, args.force, same_kind=is_generated_verilog)
    except OutputError as e:
        parser.error(str(e))
    for w in config.warnings():
        print(f"{parser.prog}: warning: {w}", file=sys.stderr)
    try:
        path = emit_verilog(build_top(config), path)
    except OSError as e:
        parser.exit(1, f"{parser.prog}: error: cannot write Verilog: {e}\n")
    if args.json:
        print(json.dumps({"verilog": path, "module": TOP_NAME, "config": config.as_dict(),
                          "key": config.key, "warnings": config.warnings()}))
    else:
        print(f"wrote {path} (module {TOP_NAME}, clk {config.clk_freq:g} Hz, IMU "
              f"{config.imu_baud:g} baud, PC {config.pc_baud:g} baud"
              f"{f', Kalman attitude frames ({config.kalman_program})' if config.kalman else ''})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
