"""Sequential CORDIC in vectoring mode: magnitude and atan2 of a vector, one iteration per clock."""
import math

from amaranth import Array, Cat, Const, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

__all__ = ["CordicVectoring", "CordicVectoringPair", "atan_table", "cordic_gain"]


def atan_table(iterations, angle_bits):
    """atan(2**-i) in binary angle units (2**angle_bits = one turn), rounded."""
    return tuple(round(math.atan(2.0 ** -i) / (2 * math.pi) * 2 ** angle_bits)
                 for i in range(iterations))


def cordic_gain(iterations):
    return math.prod(math.sqrt(1 + 2.0 ** (-2 * i)) for i in range(iterations))


class CordicVectoring(wiring.Component):
    """Rotates (|x|, y) onto the x axis.

    Input `i`: payload {x, y}, `width`-bit signed; x is taken as |x| (then |atan2| < 90 deg
    and the iteration converges). Output `o`: {magnitude: cordic_gain * |(x, y)| rounded to
    the input's LSB, angle: atan2(y, |x|) in binary angle units, 2**angle_bits = one turn}.
    Internally `guard` extra fraction bits and 2 growth bits; shifts are arithmetic (floor),
    as in gateware.kalman_model.cordic_vector. One result per iterations + 2 clocks.
    """

    @staticmethod
    def check(width, iterations, guard, angle_bits):
        for name, v, lo in (("width", width, 2), ("iterations", iterations, 1),
                            ("guard", guard, 1), ("angle_bits", angle_bits, 8)):
            if not isinstance(v, int) or isinstance(v, bool) or v < lo:
                raise ValueError(f"CORDIC {name} must be an int >= {lo}, not {v!r}")
        if iterations > width + guard:
            raise ValueError(f"{iterations} iterations shift everything out of a "
                             f"{width + guard}-bit word; use at most width + guard")

    def __init__(self, width=26, iterations=22, guard=3, angle_bits=32):
        self.check(width, iterations, guard, angle_bits)
        self.width, self.iterations, self.guard, self.angle_bits = width, iterations, guard, angle_bits
        self.table = atan_table(iterations, angle_bits)
        super().__init__({
            "i": In(stream.Signature(data.StructLayout({"x": signed(width), "y": signed(width)}))),
            "o": Out(stream.Signature(data.StructLayout({"magnitude": unsigned(width + 1),
                                                         "angle": signed(angle_bits)}))),
        })

    @staticmethod
    def _ashr(m, v, n, name):
        """Arithmetic shift right by n as a chain of 2:1 multiplexer stages."""
        for k in range(len(n)):
            nxt = Signal.like(v, name=f"{name}{k}")
            m.d.comb += nxt.eq(Mux(n[k], v >> (1 << k), v))
            v = nxt
        return v

    def elaborate(self, platform):
        m = Module()
        iw = self.width + 2 + self.guard
        x = Signal(signed(iw))
        y = Signal(signed(iw + 1))       # the residual times 2**n (docs/kalman.md, CORDIC)
        z = Signal(signed(self.angle_bits))
        n = Signal(range(self.iterations))
        busy = Signal()
        atan = Array(Const(v, signed(self.angle_bits)) for v in self.table)

        m.d.comb += [
            self.i.ready.eq(~busy & ~self.o.valid),
            self.o.payload.magnitude.eq((x + (1 << (self.guard - 1))) >> self.guard),
            self.o.payload.angle.eq(z),
        ]
        with m.If(self.o.valid & self.o.ready):
            m.d.sync += self.o.valid.eq(0)
        with m.If(self.i.valid & self.i.ready):
            m.d.sync += [x.eq(abs(self.i.payload.x) << self.guard), y.eq(self.i.payload.y << self.guard),
                         z.eq(0), n.eq(0), busy.eq(1)]
        with m.Elif(busy):
            # y < 0: rotate up (x -= y >> 2n, y = 2 (y + x), z -= atan), else down; the
            # subtraction is an addition of the complement with the carry in set
            up = y[-1]
            ys = self._ashr(m, y, Cat(Const(0, 1), n), "ys")[:iw]
            yn = Signal(signed(iw + 1))
            m.d.comb += yn.eq(y + Mux(up, x, ~x) + ~up)
            m.d.sync += [x.eq(x + Mux(up, ~ys, ys) + up), y.eq(yn << 1),
                         z.eq(z + Mux(up, ~atan[n], atan[n]) + up)]
            m.d.sync += n.eq(n + 1)
            with m.If(n == self.iterations - 1):
                m.d.sync += [busy.eq(0), self.o.valid.eq(1)]
        return m


class CordicVectoringPair(wiring.Component):
    """Two independent vectoring CORDICs sharing one set of adders and one shift pipeline.

    Same arithmetic, bit for bit, as `CordicVectoring` (and the model's cordic_vector) on
    each vector. The vectors take turns: each clock the y and z adders run one vector's
    iteration and the x adder the other's. x's correction d (y' >> 2n) is needed only two
    iterations after y' is made, so the shifter is a pipeline with one 2:1 level per
    register (cones that Yosys's xc2vp mapping keeps at one LUT4 per bit): y' is folded to
    y' ^ sign (>= 0, so shifts fill with zeros, and ~(y' >> k) = (~y') >> k), shifted by 2
    (bit 0 of n) behind the y adder, by 4 and by 8 in two more registers and by 16 inside
    the x adder's LUTs (default parameters); n >= 16 shifts all of y' out (docs/kalman.md,
    CORDIC), so those iterations add only the sign as carry, as the model's floor does. The
    inputs wait in registers OR-ed into the y adder's operand and into the second shift
    register (x's sign is folded in by the third one: x is taken as |x|); during a pass they
    are zero except in an "iteration -1" whose other operands are reset: no load multiplexers.
    The magnitude's rounding half enters in the last iteration, after x's last use, so
    magnitude = x >> guard needs no adder.

    Input `i`: {x, y}, two transfers per pass (vector 0, then vector 1, which starts it);
    output `o`: {magnitude0, angle0, magnitude1, angle1} and `raw0`, `raw1` = magnitude *
    2**guard (the operand the datapath's MAC rounds by `guard` back to the magnitude), valid
    `latency(iterations)` clocks after vector 1's transfer, held until taken.
    """

    @staticmethod
    def latency(iterations):
        """Clocks from the edge that takes vector 1 to the first clock of a valid output."""
        return 2 * iterations + 3

    @staticmethod
    def levels(width, iterations, guard):
        """Shift levels (level k shifts by 2**(k+1) on bit k of n): enough for n < 2**levels
        and no more than a larger n needs to shift all of |y'| < 2**(width + guard + 2) out."""
        yw = width + guard + 3
        full = next(k for k in range(yw) if 2 ** (k + 1) >= yw - 1)
        return min(full, (iterations - 1).bit_length())

    def __init__(self, width=26, iterations=22, guard=3, angle_bits=32):
        CordicVectoring.check(width, iterations, guard, angle_bits)
        self.width, self.iterations, self.guard, self.angle_bits = width, iterations, guard, angle_bits
        self.table = atan_table(iterations, angle_bits)
        sw = signed(width)
        iw = width + 2 + guard
        super().__init__({
            "i": In(stream.Signature(data.StructLayout({"x": sw, "y": sw}))),
            "o": Out(stream.Signature(data.StructLayout({
                "magnitude0": unsigned(width + 1), "angle0": signed(angle_bits),
                "magnitude1": unsigned(width + 1), "angle1": signed(angle_bits),
                "raw0": signed(iw), "raw1": signed(iw)}))),
        })

    def elaborate(self, platform):
        m = Module()
        it, g, ab = self.iterations, self.guard, self.angle_bits
        xw = self.width + 2 + g          # x words; y' = y 2**n has one bit more
        yw = xw + 1
        nl = self.levels(self.width, it, g)
        masked = it - 1 >= 2 ** nl       # the last iterations' corrections are 0 (+ carry)
        # the levels of each stage: P1 (behind the y adder), P2, P3, the x adder
        stage = [[], [], [], []]
        for k in range(nl):
            stage[0 if k == 0 else 3 if k == nl - 1 else min(k, 2)].append(k)

        def add(a, b, cin, w):
            """a + b + cin to w bits, one carry chain with the register a as the operand its
            carry multiplexers read: written as 2a + cin - (2 ~b + ~cin), because Yosys may
            swap an addition's operands and then needs a LUT per bit for the computed one."""
            ae, be, s = Signal(w), Signal(w), Signal(w + 1)
            m.d.comb += [ae.eq(a), be.eq(b), s.eq(Cat(cin, ae) - Cat(~cin, ~be))]
            return s[1:]

        def shift(v, ks, sel):
            for k in ks:
                v = Mux(sel[k], v >> (2 << k), v)
            return v

        def word(shape, name):
            # data words need no power-on reset (a pass resets what it reads), which leaves
            # the flip-flops' reset pin to the pass's own resets
            return Signal(shape, name=name, reset_less=True)

        # the vectors' words rotate: each adder writes *1, *2 takes *1 (the other vector's)
        x1, x2 = word(signed(xw), "x1"), word(signed(xw), "x2")
        y1, y2 = word(signed(yw), "y1"), word(signed(yw), "y2")
        z1, z2 = word(signed(ab), "z1"), word(signed(ab), "z2")
        p = [word(xw, f"p{k}") for k in (1, 2, 3)]       # (y' ^ sign) >> part of 2n
        sg = [word(1, f"sign{k}") for k in (1, 2, 3)]    # that sign: the x adder's carry
        dy = word(1, "dy")                               # y2's sign: the y/z adders' direction
        hx = word(signed(xw), "hx")                      # x << guard of the last transfer
        hy0, hy1 = word(signed(yw), "hy0"), word(signed(yw), "hy1")   # y << (guard - 1)
        n = [word(max(nl, 1), f"n{k}") for k in range(4)]   # n + 1 of each stage's word
        last = 2 * it + 2
        c = Signal(range(last + 1))      # clocks since the clock after vector 1's transfer
        busy, second = Signal(), Signal()

        # c = tau + 2, tau counted from vector 0's iteration 0 in the y adder; vector v's
        # iteration i is in the y adder at tau = 2i + v, in P1, P2, P3 one, two, three clocks
        # later and in the x adder at tau = 2i + v + 3 (making x_(i+2)); x_0 and y'_0 are
        # made by iteration -1: x injected into P2 at tau = -3 + v, y into the y adder at
        # tau = -2 + v. The atan ROM is read one clock ahead, at the address c.
        rom_init = [self.table[(a - 1) >> 1] if 1 <= a <= 2 * it else 0 for a in range(last + 1)]
        m.submodules.atan = rom = Memory(shape=signed(ab), depth=last + 1, init=rom_init,
                                         attrs={"ram_style": "block", "rom_style": "block"})
        rd = rom.read_port()
        m.d.comb += rd.addr.eq(c)

        load = self.i.valid & self.i.ready
        go = load & second
        inj = busy & (c >> 1 == 0)       # tau = -2, -1: iteration -1 in the y adder and P3
        c0 = busy & (c == 0)
        m.d.comb += self.i.ready.eq(~busy & ~self.o.valid)
        with m.If(self.o.valid & self.o.ready):
            m.d.sync += self.o.valid.eq(0)
        with m.If(load):
            m.d.sync += second.eq(~second)
            with m.If(second):
                m.d.sync += busy.eq(1)
        with m.If(busy):
            m.d.sync += c.eq(c + 1)
            with m.If(c == last):
                m.d.sync += [busy.eq(0), c.eq(0), self.o.valid.eq(1)]

        # inputs: hx takes each transfer (vector 0 is in it at vector 1's transfer, vector 1
        # the clock after), hy1 too and hy0 the one before; then zeros
        pl = self.i.payload
        with m.If(c0):
            m.d.sync += hy1.eq(0)
        with m.Elif(load):
            m.d.sync += hy1.eq(pl.y << (g - 1))
        with m.If(load | inj):
            m.d.sync += hy0.eq(hy1)
        # the magnitude's rounding half, for the last x add, shifted by the levels after P2
        rb = g - 1 + sum(2 << k for k in stage[2] + stage[3] if (it - 1) >> k & 1)
        rounded = masked and rb < xw     # else the outputs round with adders
        rb = min(rb, xw - 1)
        hlo, hbit, hhi = word(rb, "hx_lo"), word(1, "hx_round"), word(xw - rb - 1, "hx_hi")
        m.d.comb += hx.eq(Cat(hlo, hbit, hhi))
        with m.If(c0):
            m.d.sync += [hlo.eq(0), hhi.eq(0)]
        with m.Elif(load):
            m.d.sync += Cat(hlo, hbit, hhi).eq(pl.x << g)
        with m.If(busy & (c == 2 * it - 2) if rounded else Const(0)):
            m.d.sync += hbit.eq(1)
        with m.Elif(c0):
            m.d.sync += hbit.eq(0)

        # the y and z adders: y' = 2 (y' - d x), z += d atan (d = +1 for y' >= 0)
        xe = Signal(signed(yw))
        yb = Signal(yw)
        yn, ynew = Signal(yw), Signal(signed(yw))
        zn = Signal(signed(ab))
        m.d.comb += [xe.eq(x1), yb.eq((xe ^ (~dy).replicate(yw)) | hy0),
                     yn.eq(add(y2, yb, ~dy, yw)), ynew.eq(yn << 1),
                     zn.eq(add(z2, rd.data ^ dy.replicate(ab), dy, ab))]
        s = ynew[-1]
        m.d.comb += n[0].eq(c[1:])
        m.d.sync += [n[k + 1].eq(n[k]) for k in range(3)]
        with m.If(busy):
            m.d.sync += [y1.eq(ynew), y2.eq(y1), dy.eq(y1[-1])]
        with m.Else():
            m.d.sync += [y1.eq(0), y2.eq(0)]
        with m.If(go | c0):
            m.d.sync += dy.eq(1)
        with m.If(busy & (c != last)):
            m.d.sync += [z1.eq(zn), z2.eq(z1)]
        with m.If(inj):
            m.d.sync += z1.eq(0)

        # the shift pipeline and the x adder: x += d (y' >> 2n); an injected x's sign xs
        # makes x_0 = (x ^ xs) + xs = |x|
        fold = (ynew ^ s.replicate(yw))[:xw]
        xs = inj & p[1][-1]
        m.d.sync += [p[0].eq(shift(fold, stage[0], n[0])), sg[0].eq(s),
                     p[1].eq(shift(p[0], stage[1], n[1]) | hx), sg[1].eq(sg[0]),
                     p[2].eq(shift(p[1], stage[2], n[2]) ^ xs.replicate(xw)),
                     sg[2].eq(Mux(inj, xs, sg[1]))]
        with m.If(~busy | (c >= 2 ** (nl + 1) if masked else Const(0))):
            m.d.sync += p[0].eq(0)
        xb = Signal(xw)
        m.d.comb += xb.eq(shift(p[2], stage[3], n[3]))
        xn = add(x2, xb, sg[2], xw)
        with m.If(busy | go):
            m.d.sync += x2.eq(x1)
        with m.If(go | c0):
            m.d.sync += x1.eq(0)
        with m.Elif(busy):
            m.d.sync += x1.eq(xn)

        q = self.o.payload
        if rounded:
            mag0, mag1 = x2[g:], x1[g:]
        else:
            rh = 1 << (g - 1)
            mag0, mag1 = (x2 + rh) >> g, (x1 + rh) >> g
        m.d.comb += [q.magnitude0.eq(mag0), q.magnitude1.eq(mag1),
                     q.raw0.eq(Cat(Const(0, g), q.magnitude0)),
                     q.raw1.eq(Cat(Const(0, g), q.magnitude1)),
                     q.angle0.eq(z2), q.angle1.eq(z1)]
        return m
