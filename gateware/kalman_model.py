"""Bit-exact integer model of gateware.kalman: an interpreter of gateware.kalman_program
(its float reference: sim.kalman_reference).

Every quantity is an integer with a fixed binary point (docs/kalman.md lists the formats):
angles in binary angle units (2**32 = one turn), rates in 2**-30 turn/s, accelerations in
2**-19 g, covariances in 2**-32. All products round half up (`rnd`), every stored result
saturates to its width (`sat`); the gateware runs the same program, op for op.
"""
from protocol import BODY_GYRO, COUNTER_MODULO
from protocol.attitude import (STATUS_CALIB_WRITTEN, STATUS_GAP, STATUS_PITCH_DEGENERATE,
                               STATUS_ROLL_DEGENERATE, STATUS_SATURATED)
from protocol.calibration import N_REGISTERS

from . import kalman_program as kp
from .kalman_program import (ACC_SCALE_DEFAULT, ANGLE_FRAC, ATAN_TABLE, CORDIC_GAIN,  # noqa: F401
                             CORDIC_GUARD, CORDIC_ITERATIONS, CORDIC_WIDTH, DIV_FRAC, DT_EXTRA,
                             DT_MANT, GYRO_SCALE_DEFAULT, STEP_MAX)

__all__ = ["KalmanModel", "cordic_vector", "divide", "rnd", "sat", "counter_step",
           "CORDIC_ITERATIONS", "CORDIC_GUARD", "ATAN_TABLE", "CORDIC_GAIN",
           "ACC_SCALE_DEFAULT", "GYRO_SCALE_DEFAULT", "STATUS_CALIB", "DT_MANT", "CORDIC_WIDTH",
           "DT_EXTRA"]

STATUS_CALIB = STATUS_CALIB_WRITTEN

# the channels behind each angle, from the one body-axis table (protocol.BODY_ACC/BODY_GYRO):
# pitch = atan2(-x, sqrt(y^2 + z^2)) grows with wy, roll = atan2(y, sqrt(x^2 + z^2)) with wx
GYRO_PITCH, GYRO_ROLL = BODY_GYRO[1], BODY_GYRO[0]


def sat(v, width):
    lo, hi = -(1 << (width - 1)), (1 << (width - 1)) - 1
    return (lo, True) if v < lo else (hi, True) if v > hi else (v, False)


def rnd(p, sh):
    """Round half up (toward +inf on ties), arithmetic shift right by sh >= 0."""
    return (p + (1 << (sh - 1))) >> sh if sh > 0 else p


def wrap(v, width):
    """The low `width` bits of v as a signed number (a narrower port of a wider word)."""
    v &= (1 << width) - 1
    return v - (1 << width) if v >> (width - 1) else v


def cordic_vector(x, y, iterations=CORDIC_ITERATIONS, guard=CORDIC_GUARD, table=ATAN_TABLE):
    """Vectoring CORDIC on (|x|, y): (CORDIC_GAIN * |(x, y)| rounded, atan2(y, |x|) in BAM).
    y holds the residual times 2**i, so only x is shifted (by 2i) and y never truncates."""
    x = abs(x) << guard
    y <<= guard
    z = 0
    for i in range(iterations):
        if y >= 0:
            x, y, z = x + (y >> 2 * i), 2 * (y - x), z + table[i]
        else:
            x, y, z = x - (y >> 2 * i), 2 * (y + x), z - table[i]
    return rnd(x, guard), z


def divide(n, d, frac):
    """trunc(n * 2**frac / d) for d > 0; |n| >= d saturates to +-(2**frac - 1), so d <= 0
    saturates too (gateware.divider.SerialDivider does the same)."""
    m = abs(n)
    q = (1 << frac) - 1 if m >= d else (m << frac) // d
    return -q if n < 0 else q


def counter_step(counter, prev):
    """Frame periods since the previous sample's counter (1 for the first), at most STEP_MAX."""
    if prev is None:
        return 1
    return min((counter - prev - 1) % COUNTER_MODULO + 1, STEP_MAX)


class KalmanModel:
    """One attitude result per IMU sample, exactly as gateware.kalman.KalmanDatapath running
    `program`. `rate_index` and `sensitivity_index` are those in force when a sample arrives
    (set them between steps, as the relay's ConfigTracker changes them)."""

    def __init__(self, rate_index=3, sensitivity_index=0, program=kp.SEED):
        self.program = program
        self.rate_index = rate_index
        self.sensitivity_index = sensitivity_index
        self.regs = [0] * N_REGISTERS       # the calibration registers
        self.r = {}                         # the register file's other words
        self.out = [0, 0, 0, 0]
        self.degen = self.sat_flag = self.calib_flag = False
        self.prev_counter = None
        self._ctx = None
        self._compiled = {}
        self._run(program.reset)

    def write(self, addr, value):
        if 0 <= addr < N_REGISTERS:
            self.regs[addr] = value & 0xFFFF
            self.calib_flag = True

    def step(self, counter, raw, gap=False):
        """raw: the six counts in wire order. Returns (counter, pitch, roll, pitch_bias,
        roll_bias, status) with the int16 fields of protocol.attitude."""
        self._ctx = dict(raw=raw, gap=bool(gap), counter=counter, rate=self.rate_index,
                         sens=self.sensitivity_index, step=counter_step(counter, self.prev_counter))
        self.prev_counter = counter
        c = self._ctx
        self._raw, self._rate, self._sens, self._step = c["raw"], c["rate"], c["sens"], c["step"]
        self._dtx = DT_EXTRA[self._rate]
        self._result = None
        self._run(self.program.sample)
        return self._result

    # --- the interpreter: each op becomes a closure once, with its operands resolved ----------
    def _getter(self, x):
        regs, r = self.regs, self.r
        if isinstance(x, kp.Reg):
            name = x.name
            return lambda: r.get(name, 0)
        if isinstance(x, kp.Const):
            v = x.value
            return lambda: v
        if isinstance(x, kp.RateConst):
            vals = x.values
            return lambda: vals[self._rate]
        if isinstance(x, kp.Cal):
            a = x.addr
            return lambda: regs[a]
        if isinstance(x, kp.Conv):
            ch, off, sg = x.channel, x.offset, -1 if x.negate else 1
            return lambda: sg * (self._raw[ch] * 64 - regs[off])
        if isinstance(x, kp.Scale):
            a, gyro = x.addr, x.gyro
            return lambda: regs[a] or (GYRO_SCALE_DEFAULT if gyro
                                       else ACC_SCALE_DEFAULT[self._sens])
        if isinstance(x, kp.Step):
            return lambda: self._step
        if isinstance(x, kp.CordicOut):
            lane, k = x.lane, 0 if x.what == "mag" else 1
            return lambda: self.cordic[lane][k]
        if isinstance(x, kp.DivOut):
            return lambda: self.quotient
        if isinstance(x, kp.Abs):
            g = self._getter(x.reg)
            return lambda: abs(g())
        raise TypeError(f"not an operand: {x!r}")

    def _compile(self, ops):
        out = []
        for op in ops:
            if isinstance(op, kp.Mac):
                out.append(self._compile_mac(op))
            elif isinstance(op, kp.CordicStart):
                gs = [self._getter(v) for v in (op.x0, op.y0, op.x1, op.y1)]

                def start(gs=gs):
                    v = [wrap(g(), CORDIC_WIDTH) for g in gs]
                    self.cordic = (cordic_vector(v[0], v[1]), cordic_vector(v[2], v[3]))
                out.append(start)
            elif isinstance(op, kp.DivStart):
                n, d = self._getter(op.num), self._getter(op.den)

                def div(n=n, d=d):
                    self.quotient = divide(n(), d(), DIV_FRAC)
                out.append(div)
            elif isinstance(op, kp.Output):
                out.append(self._output)
            elif isinstance(op, kp.UnlessDegen):
                block = self._compile(op.ops)

                def unless(block=block):
                    if not self.degen:
                        for f in block:
                            f()
                out.append(unless)
            elif not isinstance(op, (kp.CordicWait, kp.DivWait)):
                raise TypeError(f"not an op: {op!r}")
        return out

    def _run(self, ops):
        key = id(ops)                   # the program's own tuples: no deep hash per sample
        if key not in self._compiled:
            self._compiled[key] = self._compile(ops)
        for f in self._compiled[key]:
            f()

    def _compile_mac(self, op):
        a, b, c = self._getter(op.a), self._getter(op.b), self._getter(op.c)
        sh = op.shift
        if isinstance(sh, kp.DtShift):
            base = sh.base
            shift = lambda: base + self._dtx  # noqa: E731
        else:
            shift = lambda: sh  # noqa: E731
        width, sub, zd, d = op.width, op.sub, op.zero_if_degen, op.dst
        if isinstance(d, kp.Reg):
            name, r = d.name, self.r

            def store(v):
                r[name] = v
        elif isinstance(d, kp.Cal):
            addr, regs = d.addr, self.regs

            def store(v):
                regs[addr] = v
        elif isinstance(d, kp.Out):
            k, outw = d.index, self.out

            def store(v):
                outw[k] = v
        elif d is kp.DEGEN:
            def store(v):
                self.degen = v < 0
        else:
            raise TypeError(f"not a destination: {d!r}")

        wtop = 1 << (kp.WINDOW_W - 1)

        def mac():
            if zd and self.degen:
                store(0)
                return
            q, k = a() * b(), shift()
            w = q >> k                          # the product window, kept to WINDOW_W bits
            if not -wtop <= w < wtop:
                w = (w + wtop) % (2 * wtop) - wtop
            p = w + ((q >> (k - 1)) & 1 if k else 0)   # = rnd(q, k) inside the window
            v, s = sat(c() - p if sub else c() + p, width)
            self.sat_flag |= s
            store(v)
        return mac

    def _output(self):
        status = ((STATUS_PITCH_DEGENERATE | STATUS_ROLL_DEGENERATE) * self.degen
                  | STATUS_GAP * self._ctx["gap"] | STATUS_SATURATED * self.sat_flag
                  | STATUS_CALIB * self.calib_flag | self.program.status)
        self.sat_flag = self.calib_flag = False
        self._result = (self._ctx["counter"], *self.out, status)
