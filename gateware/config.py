"""`RelayConfig`: every option of the imu_relay, validated once, before any component exists.

Every path that builds or simulates a relay takes one of these: `IMURelay(config)`,
`boards.top.BoardTop(config)`, `python -m gateware.build`, `python -m boards.build`,
`python -m sim.board` (sim.backends.Scenario.relay), `python -m host record --sim` and the
cocotb testbenches (tests/cocotb/params.py). Command lines get the same flags from
`RelayConfig.add_arguments(parser)` and the object from `RelayConfig.from_args(args)`.

Ranges (checked in `__post_init__` with gateware.checks, whose rules the components apply to
their own arguments too; the bounds are what the hardware and tools can hold):

  --clk-freq HZ        1 kHz .. 1 GHz (beyond any FPGA fabric clock this relay meets timing at;
                       the phase accumulators stay under 64 bits over the whole range)
  --imu-baud, --pc-baud  300 .. clk/16 (the UART receiver samples each bit 16 times)
  --debounce-ms MS     one clock .. 1000 ms (a contact that bounces for a second is broken)
  --fifo-depth N       1 .. 8192 bytes (the iCEBreaker's UP5K holds 15 KiB of block RAM in
                       all; 8192 bytes is 0.7 s of a 115 200 baud line)
  --cmd-fifo-depth N   1 .. 8192 bytes, the PC -> IMU buffer
  --kalman             the fixed-point Kalman datapath and its attitude frames
  --max-frame-rate HZ  the highest IMU frame rate the relay must carry, 1 .. 100 000 frames/s;
                       with --kalman each frame, its result and its attitude frame must fit one
                       frame period (an error otherwise)
  --status             link-health telemetry: status frames (protocol/status.py) to the PC on
                       request (byte 0x05 on pc_rx, not forwarded to the IMU) and periodically
  --status-period-s S  0 (on request only) or 0.01 .. 3600 s (default 1); a status frame may
                       take at most half the PC line (an error otherwise)

No Amaranth import here: command lines (host) parse and check relay options cheaply (only a
--kalman check compiles the datapath's program, once, for its clocks per sample).

A configuration that is legal but cannot relay the IMU stream without loss (the PC line slower
than the stream at --max-frame-rate, or an IMU burst longer than the FIFO) is built, and
`warnings()` says why in one line each.
"""
import argparse
import dataclasses
import functools
import hashlib
import json
import math

from protocol import FRAME_LEN, UART_BITS_PER_BYTE
from protocol.attitude import ATT_LEN
from protocol.status import STATUS_LEN

from .checks import (MIN_OVERSAMPLING, ParameterError, check_integer, check_number, check_rate,
                     debounce_cycles)

__all__ = ["RelayConfig", "ConfigError", "FLAGS", "kalman_cycles_per_sample",
           "IMU_BAUD_MARGIN"]

CLK_FREQ_RANGE = (1e3, 1e9)
BAUD_MIN = 300
DEBOUNCE_MS_MAX = 1000
FIFO_DEPTH_RANGE = (1, 8192)
FRAME_RATE_RANGE = (1, 100_000)
STATUS_PERIOD_RANGE = (0.01, 3600)   # s; an hour is beyond any useful health report
IMU_BAUD_MARGIN = 0.98           # a real IMU may run slow: the Atomic IMU is 1.4 % slow



@functools.lru_cache(maxsize=None)
def kalman_cycles_per_sample(program=None):
    """The datapath's worst case of clocks per sample (result plus the covariance update for
    the next sample), from its compiled schedule (gateware.kalman_compiler)."""
    from . import kalman_program
    from .kalman_compiler import compile_program
    return compile_program(program or kalman_program.SEED).worst_sample_cycles()


FLAGS = {"clk_freq": "--clk-freq", "imu_baud": "--imu-baud", "pc_baud": "--pc-baud",
         "debounce_ms": "--debounce-ms", "fifo_depth": "--fifo-depth",
         "cmd_fifo_depth": "--cmd-fifo-depth", "kalman": "--kalman",
         "max_frame_rate": "--max-frame-rate", "status": "--status",
         "status_period_s": "--status-period-s"}
_STATUS_FIELDS = ("status", "status_period_s")


# A relay option out of its range: gateware.checks' one exception type for a bad parameter,
# here with a one-line message naming the flag.
ConfigError = ParameterError


@dataclasses.dataclass(frozen=True)
class RelayConfig:
    clk_freq: float = 100e6          # Hz; the XUP-V2P oscillator
    imu_baud: float = 115200         # the real Atomic IMU runs at 113 636, within tolerance
    pc_baud: float = 115200
    debounce_ms: float = 10
    fifo_depth: int = 64             # IMU -> PC bytes
    cmd_fifo_depth: int = 16         # PC -> IMU bytes waiting while a config byte goes out
    kalman: bool = False
    max_frame_rate: float = 300      # frames/s; the thesis's fastest rate
    # off by default: the PC stream stays the stock IMU byte stream (tools that read a stock
    # Atomic IMU keep working) and the default relay, its size and its figures are unchanged
    status: bool = False
    status_period_s: float = 1.0     # with --status: once a second, 33 bytes = 0.3 % of 115200

    def __post_init__(self):
        put = lambda name, v: object.__setattr__(self, name, v)     # noqa: E731 (frozen)
        clk = check_number("--clk-freq", self.clk_freq, *CLK_FREQ_RANGE, unit=" Hz")
        put("clk_freq", clk)
        for name in ("imu_baud", "pc_baud"):
            flag = FLAGS[name]
            baud = check_number(flag, getattr(self, name), BAUD_MIN, CLK_FREQ_RANGE[1])
            check_rate(clk, baud, clk_name="--clk-freq", baud_name=flag)   # the UARTs' own rule
            put(name, baud)
        ms = check_number("--debounce-ms", self.debounce_ms, hi=DEBOUNCE_MS_MAX, unit=" ms")
        debounce_cycles(clk, ms, clk_name="--clk-freq", ms_name="--debounce-ms")   # ConfigButton's
        put("debounce_ms", ms)
        for name in ("fifo_depth", "cmd_fifo_depth"):
            put(name, check_integer(FLAGS[name], getattr(self, name), *FIFO_DEPTH_RANGE))
        if not isinstance(self.kalman, bool):
            raise ParameterError(f"--kalman is on or off, not {self.kalman!r}")
        rate = check_number("--max-frame-rate", self.max_frame_rate, *FRAME_RATE_RANGE,
                            unit=" frames/s")
        put("max_frame_rate", rate)
        if self.kalman:
            self._check_kalman_fits()
        if not isinstance(self.status, bool):
            raise ParameterError(f"--status is on or off, not {self.status!r}")
        period = check_number("--status-period-s", self.status_period_s, 0, STATUS_PERIOD_RANGE[1],
                              unit=" s")
        if 0 < period < STATUS_PERIOD_RANGE[0]:
            raise ParameterError(f"--status-period-s must be 0 (on request only) or at least "
                              f"{STATUS_PERIOD_RANGE[0]:g} s, not {period:g}")
        frame_s = STATUS_LEN * UART_BITS_PER_BYTE / self.pc_baud
        if self.status and period and 2 * frame_s > period:
            raise ParameterError(f"--status-period-s {period:g}: a status frame takes "
                              f"{frame_s * 1e3:.1f} ms at --pc-baud {self.pc_baud:g}; the period "
                              f"must be at least {2 * frame_s:.3g} s (half the line at most)")
        put("status_period_s", period)

    def _check_kalman_fits(self):
        """Each IMU frame, its attitude result and its attitude frame fit in one frame period
        at --max-frame-rate, so that no IMU byte ever waits for an attitude frame."""
        rate = self.max_frame_rate
        imu_time = FRAME_LEN * UART_BITS_PER_BYTE / (self.imu_baud * IMU_BAUD_MARGIN)
        spare = 1 / rate - imu_time - kalman_cycles_per_sample() / self.clk_freq
        if spare <= 0:
            raise ParameterError(f"--max-frame-rate {rate:g}: IMU frames of "
                                 f"{imu_time * 1e3:.2f} ms at {self.imu_baud:g} baud "
                                 f"(--imu-baud) do not fit; lower it")
        need = ATT_LEN * UART_BITS_PER_BYTE / spare
        if self.pc_baud < need:
            raise ParameterError(f"--pc-baud {self.pc_baud:g}: attitude frames (--kalman) do not "
                                 f"fit between IMU frames at --max-frame-rate {rate:g}; "
                                 f"--pc-baud must be at least {need:.0f}")

    def warnings(self):
        """One line per reason this legal configuration cannot relay the IMU stream without
        loss at --max-frame-rate."""
        out = []
        frame = FRAME_LEN + (ATT_LEN if self.kalman else 0)
        need = self.max_frame_rate * frame * UART_BITS_PER_BYTE
        if self.status and self.status_period_s:
            need += STATUS_LEN * UART_BITS_PER_BYTE / self.status_period_s
        if self.pc_baud < need:
            out.append(f"--pc-baud {self.pc_baud:g} is below the {need:.0f} baud that "
                       f"{self.max_frame_rate:g} frames/s (--max-frame-rate) need: the relay "
                       f"will drop IMU bytes")
        elif self.pc_baud < self.imu_baud:
            # a frame arrives at the IMU's rate and leaves at the PC's: the FIFO holds the rest
            backlog = math.ceil(FRAME_LEN * (1 - self.pc_baud / self.imu_baud)) + 1
            if backlog > self.fifo_depth:
                out.append(f"--fifo-depth {self.fifo_depth} cannot hold the {backlog} bytes an "
                           f"IMU frame leaves behind with --pc-baud {self.pc_baud:g} below "
                           f"--imu-baud {self.imu_baud:g}")
        return out

    # --- identity -----------------------------------------------------------------------------

    def as_dict(self):
        d = dataclasses.asdict(self)
        if not self.status:         # a relay without telemetry keeps its pre-telemetry key
            for name in _STATUS_FIELDS:
                del d[name]
        return d

    @property
    def key(self):
        """Short stable hash of the canonical field values (build caches are keyed on it)."""
        text = json.dumps(self.as_dict(), sort_keys=True)     # numbers are floats or ints
        return hashlib.sha1(text.encode()).hexdigest()[:12]

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)

    # --- command lines ------------------------------------------------------------------------

    @classmethod
    def add_arguments(cls, parser, *, clk_help=None, title="relay options"):
        """Add the relay's flags to `parser` (an argument group `title`). Every flag defaults
        to None, so `from_args` and `given` can tell what the user set."""
        d = cls()
        g = parser.add_argument_group(title) if title else parser
        clk, baud, ms, fifo, rate = _RANGES
        g.add_argument("--clk-freq", metavar="HZ", type=clk,
                       help=(clk_help or f"relay clock, Hz (default {d.clk_freq:g})")
                       + f"; {clk.range_text}")
        g.add_argument("--imu-baud", metavar="BD", type=baud,
                       help=f"IMU UART baud (default {d.imu_baud:g}; the real Atomic IMU runs "
                            f"at 113636, within the receiver's tolerance); {baud.range_text}")
        g.add_argument("--pc-baud", metavar="BD", type=baud,
                       help=f"PC UART baud (default {d.pc_baud:g}); at least the IMU's for a "
                            f"lossless relay at full IMU line load; {baud.range_text}")
        g.add_argument("--debounce-ms", metavar="MS", type=ms,
                       help=f"button debounce window, ms (default {d.debounce_ms:g}; "
                            f"{ms.range_text})")
        g.add_argument("--fifo-depth", metavar="N", type=fifo,
                       help=f"IMU -> PC FIFO, bytes (default {d.fifo_depth}, {fifo.range_text})")
        g.add_argument("--cmd-fifo-depth", metavar="N", type=fifo,
                       help=f"PC -> IMU FIFO, bytes (default {d.cmd_fifo_depth}, "
                            f"{fifo.range_text})")
        g.add_argument("--kalman", action="store_true", default=None,
                       help="with the fixed-point Kalman datapath: attitude frames follow the "
                            "IMU frames on the PC stream")
        g.add_argument("--max-frame-rate", metavar="HZ", type=rate,
                       help=f"highest IMU frame rate to carry, frames/s (default "
                            f"{d.max_frame_rate:g}; {rate.range_text}); with --kalman the "
                            f"attitude frames must fit")
        g.add_argument("--status", action="store_true", default=None,
                       help="link-health telemetry: status frames to the PC on request (byte "
                            "0x05) and every --status-period-s")
        period = _stated(_float_arg, f"0 (on request only) or {STATUS_PERIOD_RANGE[0]:g}.."
                         f"{STATUS_PERIOD_RANGE[1]:g} s", 0, STATUS_PERIOD_RANGE[1], float)
        g.add_argument("--status-period-s", metavar="S", type=period,
                       help=f"with --status: seconds between status frames (default "
                            f"{d.status_period_s:g}; {period.range_text})")

    @classmethod
    def given(cls, args):
        """The flags the user set on the command line."""
        return [flag for name, flag in FLAGS.items() if getattr(args, name, None) is not None]

    @classmethod
    def from_args(cls, args, **defaults):
        """The configuration the parsed `args` describe; `defaults` stand in for flags the user
        did not give (e.g. a board's clock). Raises ConfigError."""
        values = {**defaults, **{name: getattr(args, name) for name in FLAGS
                                 if getattr(args, name, None) is not None}}
        if getattr(args, "status_period_s", None) is not None and getattr(args, "status", None) is None:
            values["status"] = True         # a period asks for telemetry
        return cls(**values)


def _float_arg(text):
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None


def _int_arg(text):
    try:
        return int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None


def _stated(conv, range_text, lo, hi, kind, lo_open=False):
    """`conv` carrying its option's range, for --help and tests/test_hostile.py; the range
    itself is enforced by RelayConfig (exit 2 through ConfigError), where the bounds that
    depend on other options (a baud on the clock) are known."""
    def convert(text):
        return conv(text)
    convert.range_text, convert.lo, convert.hi, convert.kind = range_text, lo, hi, kind
    convert.lo_open, convert.enforced_by_type = lo_open, False
    return convert


_RANGES = (
    _stated(_float_arg, f"{CLK_FREQ_RANGE[0]:g}..{CLK_FREQ_RANGE[1]:g}", *CLK_FREQ_RANGE, float),
    _stated(_float_arg, f"{BAUD_MIN}..clock/{MIN_OVERSAMPLING}", BAUD_MIN,
            CLK_FREQ_RANGE[1] / MIN_OVERSAMPLING, float),
    _stated(_float_arg, f"one clock..{DEBOUNCE_MS_MAX} ms", 0, DEBOUNCE_MS_MAX, float, lo_open=True),
    _stated(_int_arg, f"{FIFO_DEPTH_RANGE[0]}..{FIFO_DEPTH_RANGE[1]}", *FIFO_DEPTH_RANGE, int),
    _stated(_float_arg, f"{FRAME_RATE_RANGE[0]}..{FRAME_RATE_RANGE[1]}", *FRAME_RATE_RANGE, float),
)
