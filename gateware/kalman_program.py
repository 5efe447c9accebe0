"""Programs of the Kalman datapath: typed op lists, the one source of the gateware and its model.

A program is a `reset` list (run once after reset) and a `sample` list (run per IMU sample).
Its ops (docs/kalman.md, "Programs"):

* `Mac(dst, a, b, c, shift, width, sub, zero_if_degen)`: dst = sat_width(c +- rnd(a * b, shift))
  on the one multiplier; rnd rounds half up. Every data operation, additions included (b = 1).
* `CordicStart(x0, y0, x1, y1)` / `CordicWait()`: two vectoring passes on the CORDIC pair.
* `DivStart(num, den)` / `DivWait()`: trunc(num * 2**DIV_FRAC / den) on the serial divider.
* `Output()`: the attitude result (the four `Out` words, the status) until taken.
* `UnlessDegen(ops)`: ops skipped when the sample was degenerate.

Operands: `Reg` (a word of the register file), `Const` and `RateConst` (constants, the latter
one value per `protocol.RATES_HZ` index, picked by the rate of the sample), `Cal` (a
calibration register), `Conv` (a channel conversion, see below), `Scale`, `Step` (the counter
step of the sample, 1..STEP_MAX), `CordicOut`, `DivOut`, `Abs` (CORDIC inputs only).
Destinations: `Reg`, `Cal` (reset only), `Out(k)`, `DEGEN` (the degenerate flag = result < 0).
Shifts: an int, or `DtShift(base)` = base + DT_EXTRA[rate].

gateware.kalman_model interprets a program; gateware.kalman_compiler schedules it onto the
datapath (gateware.kalman). All constants of a program are computed here, once.
"""
import math
from dataclasses import dataclass

from protocol import (ACC_V_PER_G, ADC_COUNTS, BODY_ACC, BODY_GYRO, GYRO_V_PER_DPS, RATES_HZ,
                      SENSITIVITIES_G, VREF)
from protocol.calibration import ACC_SCALE_LSB_G, GYRO_SCALE_LSB_TURN_S, REG, REG_RESET

from .cordic import atan_table, cordic_gain

__all__ = ["Reg", "Const", "RateConst", "Cal", "Conv", "Scale", "Step", "CordicOut", "DivOut",
           "Abs", "Out", "DEGEN", "DtShift", "Mac", "CordicStart", "CordicWait", "DivStart",
           "DivWait", "Output", "UnlessDegen", "Program", "seed_program", "SEED", "program_named",
           "MUL_W", "WINDOW_W", "WIDTHS", "STEP_MAX", "DIV_FRAC", "CORDIC_WIDTH", "CORDIC_ITERATIONS",
           "CORDIC_GUARD", "ANGLE_FRAC", "ATAN_TABLE", "CORDIC_GAIN", "DT_EXTRA", "DT_MANT",
           "ACC_SCALE_DEFAULT", "GYRO_SCALE_DEFAULT"]


# --- operands ------------------------------------------------------------------------
@dataclass(frozen=True)
class Reg:
    name: str


@dataclass(frozen=True)
class Const:
    value: int


@dataclass(frozen=True)
class RateConst:
    values: tuple


@dataclass(frozen=True)
class Cal:
    """Calibration register `addr` (protocol.calibration), 16 bits unsigned."""
    addr: int


@dataclass(frozen=True)
class Conv:
    """+-(raw[channel] * 64 - Cal(offset)): an ADC count against its Q10.6 offset."""
    channel: int
    negate: bool
    offset: int


@dataclass(frozen=True)
class Scale:
    """Cal(addr), or when it holds 0 the default: ACC_SCALE_DEFAULT of the sensitivity, or
    GYRO_SCALE_DEFAULT when `gyro`."""
    addr: int
    gyro: bool


@dataclass(frozen=True)
class Step:
    pass


@dataclass(frozen=True)
class CordicOut:
    lane: int
    what: str           # "mag" | "ang"


@dataclass(frozen=True)
class DivOut:
    pass


@dataclass(frozen=True)
class Abs:
    reg: Reg


@dataclass(frozen=True)
class Out:
    index: int          # 0 pitch, 1 roll, 2 pitch_bias, 3 roll_bias


@dataclass(frozen=True)
class _Degen:
    pass


DEGEN = _Degen()


@dataclass(frozen=True)
class DtShift:
    base: int


# --- ops -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Mac:
    dst: object
    a: object
    b: object
    c: object
    shift: object
    width: int
    sub: bool = False
    zero_if_degen: bool = False


@dataclass(frozen=True)
class CordicStart:
    x0: object
    y0: object
    x1: object
    y1: object


@dataclass(frozen=True)
class CordicWait:
    pass


@dataclass(frozen=True)
class DivStart:
    num: Reg
    den: Reg


@dataclass(frozen=True)
class DivWait:
    pass


@dataclass(frozen=True)
class Output:
    pass


@dataclass(frozen=True)
class UnlessDegen:
    ops: tuple


@dataclass(frozen=True)
class Program:
    name: str
    reset: tuple
    sample: tuple
    status: int = 0     # protocol.attitude status bits set in every result (which program)


# --- the datapath's fixed formats -------------------------------------------------------
MUL_W = 35                      # multiplier operands and register file words, signed
WINDOW_W = MUL_W + 3            # the product window rnd(a * b, shift) is kept to this many bits
WIDTHS = (16, 24, 32, 35)       # widths a result saturates to
STEP_MAX = 255                  # a longer counter gap is predicted as 255 frame periods
DIV_FRAC = 34
CORDIC_WIDTH = 26               # |b| < 2**23 and K * |b| < 2**25: inputs fit 26 bits signed
CORDIC_ITERATIONS = 22
CORDIC_GUARD = 3
ANGLE_FRAC = 32                 # binary angle: 2**32 = one turn
ATAN_TABLE = atan_table(CORDIC_ITERATIONS, ANGLE_FRAC)
CORDIC_GAIN = cordic_gain(CORDIC_ITERATIONS)

# dt = DT_MANT * 2**-(23 + DT_EXTRA): one format, 2**-24 s, for every rate (mantissas of 16-18
# bits; one format means one product shift per dt product)
DT_EXTRA = tuple(1 for f in RATES_HZ)
DT_MANT = tuple(round(2 ** (23 + x) / f) for f, x in zip(RATES_HZ, DT_EXTRA))

# defaults of the scale registers (value 0): thesis conversions, section 3.4
ACC_SCALE_DEFAULT = tuple(round(VREF / (ACC_V_PER_G[s] * ADC_COUNTS) / ACC_SCALE_LSB_G)
                          for s in SENSITIVITIES_G)
GYRO_SCALE_DEFAULT = round(VREF / ADC_COUNTS / GYRO_V_PER_DPS / 360 / GYRO_SCALE_LSB_TURN_S)


def _cal_reset():
    return tuple(Mac(Cal(a), Const(v), Const(1), Const(0), 0, MUL_W)
                 for a, v in sorted(REG_RESET.items()))


def seed_program(r=0.3, q_angle=0.001, q_gyro=0.003, p0=1.0):
    """The thesis's per-axis (angle, gyro bias) Kalman filter, the host's "seed" method, for
    pitch and roll (docs/kalman.md: formats and error budget)."""
    bias_frac, p_frac, k_frac = 30, 32, DIV_FRAC
    p_one = round(p0 * 2 ** p_frac)
    kc = round(CORDIC_GAIN * 2 ** 16)            # Q1.16
    k2c = round(CORDIC_GAIN ** 2 * 2 ** 15)      # Q2.15
    dtqa = RateConst(tuple(round(q_angle / f * 2 ** p_frac) for f in RATES_HZ))
    dtqg = RateConst(tuple(round(q_gyro / f * 2 ** p_frac) for f in RATES_HZ))
    dtm = RateConst(DT_MANT)
    one, zero = Const(1), Const(0)
    R = Reg
    # pitch = atan2(-x, sqrt(y^2 + z^2)) grows with wy, roll = atan2(y, sqrt(x^2 + z^2)) with wx
    gyros = (BODY_GYRO[1], BODY_GYRO[0])
    acc = [Mac(R(f"b{j}"), Conv(ch, sg < 0, REG["acc_offset_ax"] + ch),
               Scale(REG["acc_scale_ax"] + ch, False), zero, 8, 24)
           for j, (ch, sg) in enumerate(BODY_ACC)]
    rates = [Mac(R(f"nd{k}"), Conv(ch, sg < 0, REG["gyro_offset_pitch"] + k),
                 Scale(REG["gyro_scale_pitch"] + k, True), R(f"bias{k}"), 0, 35, sub=True)
             for k, (ch, sg) in enumerate(gyros)]
    # dts, 2 dts and 4 dts: each dt product below then shifts by the same 24 bits
    # (Step is readable from the second slot after idle: the conversions first)
    front = (acc[0], Mac(R("dts"), Step(), dtm, zero, 0, 35), *acc[1:], *rates,
             Mac(R("dts2"), R("dts"), Const(2), zero, 0, 35),
             Mac(R("dts4"), R("dts"), Const(4), zero, 0, 35),
             Mac(R("thr"), Const(k2c), Cal(REG["acc_min"]), zero, 8, 32),
             Mac(R("kbx"), Const(-kc), R("b0"), zero, 16, 32),
             Mac(R("kby"), Const(kc), R("b1"), zero, 16, 32),
             *(Mac(R(f"a{k}"), R("dts4"), R(f"nd{k}"), R(f"a{k}"), DtShift(23), 32, sub=True)
               for k in range(2)))
    predict = (Mac(R("p00"), R("dts2"), R("p01"), R("p00"), DtShift(23), 35, sub=True),
               Mac(R("p00"), Step(), dtqa, R("p00"), 0, 35),
               Mac(R("p01"), R("dts"), R("p11"), R("p01"), DtShift(23), 35, sub=True),
               Mac(R("p11"), Step(), dtqg, R("p11"), 0, 35),
               Mac(R("s"), one, R("p00"), Const(round(r * 2 ** p_frac)), 0, 35))
    update = []
    for k, z in enumerate(("zp", "zr")):
        update.append(Mac(R(f"y{k}"), R(f"a{k}"), one, R(z), 0, 32, sub=True, zero_if_degen=True))
    for k in range(2):
        update += [Mac(R(f"a{k}"), R("k0"), R(f"y{k}"), R(f"a{k}"), k_frac, 32),
                   Mac(R(f"bias{k}"), R("k1"), R(f"y{k}"), R(f"bias{k}"),
                       k_frac + ANGLE_FRAC - bias_frac, 32)]
    update += [Mac(Out(k), R(v), one, zero, sh, 16)
               for k, (v, sh) in enumerate((("a0", 16), ("a1", 16), ("bias0", 14), ("bias1", 14)))]
    pupdate = (Mac(R("p11"), R("k1"), R("p01"), R("p11"), k_frac, 35, sub=True),
               Mac(R("p01"), R("k0"), R("p01"), R("p01"), k_frac, 35, sub=True),
               Mac(R("p00"), R("k0"), R("p00"), R("p00"), k_frac, 35, sub=True))
    sample = (
        *front,
        CordicStart(Abs(R("b2")), R("b1"), Abs(R("b2")), R("b0")),   # |(z, y)|, |(z, x)|
        *predict,                       # the covariance and gains, while the CORDIC runs
        DivStart(R("p00"), R("s")),
        CordicWait(),
        Mac(R("m1"), CordicOut(0, "mag"), one, zero, 0, 35),
        Mac(R("m2"), CordicOut(1, "mag"), one, zero, 0, 35),
        CordicStart(R("m1"), R("kbx"), R("m2"), R("kby")),           # the two angles
        DivWait(),
        Mac(R("k0"), DivOut(), one, zero, 0, 35),
        DivStart(R("p01"), R("s")), DivWait(),
        Mac(R("k1"), DivOut(), one, zero, 0, 35),
        CordicWait(),
        Mac(R("zp"), CordicOut(0, "ang"), one, zero, 0, 32),
        Mac(R("zr"), CordicOut(1, "ang"), one, zero, 0, 32),
        # K^2 |a| below K^2 * acc_min: no accelerometer angle
        Mac(R("mc"), CordicOut(0, "mag"), one, zero, 0, 35),
        Mac(DEGEN, R("thr"), one, R("mc"), 0, 35, sub=True),
        *update,
        Output(),
        UnlessDegen(pupdate),           # the covariance update, off the latency path
    )
    reset = (*_cal_reset(),
             *(Mac(R(n), zero, zero, zero, 0, 35) for n in ("a0", "a1", "bias0", "bias1", "p01")),
             Mac(R("p00"), Const(p_one), one, zero, 0, 35),
             Mac(R("p11"), Const(p_one), one, zero, 0, 35))
    return Program("seed", reset, sample)


SEED = seed_program()


def program_named(name):
    """The Program a `--kalman NAME` build runs (protocol.attitude.PROGRAMS)."""
    if name == "seed":
        return SEED
    if name in ("gkf", "gkf-atomic"):
        from .kalman_gkf import GKF, GKF_ATOMIC
        return GKF if name == "gkf" else GKF_ATOMIC
    raise ValueError(f"no datapath program {name!r}")
