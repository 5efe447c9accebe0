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
    """Rotates (x, y), x >= 0, onto the x axis.

    Input `i`: payload {x, y}, `width`-bit signed (x must be >= 0; then |atan2| < 90 deg and
    the iteration converges). Output `o`: {magnitude: cordic_gain * |(x, y)| rounded to the
    input's LSB, angle: atan2(y, x) in binary angle units, 2**angle_bits = one turn}.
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
            m.d.sync += [x.eq(self.i.payload.x << self.guard), y.eq(self.i.payload.y << self.guard),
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

    Same arithmetic, bit for bit, as `CordicVectoring` on each vector. The two vectors take
    turns: each clock the y/z adders run one vector's iteration and the x adder the other's.
    x's correction y' >> 2n is needed two iterations after y' is made, so the shifter is a
    pipeline of one 2:1 level per register (an abc-friendly cone): y' is folded to
    y' ^ sign (>= 0, so every shift fills with zeros and ~(y' >> k) = (y' ^ -1) >> k), shifted
    by 2 (n bit 0) behind the y adder, by 4 and by 8 in two more registers, and by 16 inside
    the x adder's LUTs; n >= 16 shifts everything out (docs/kalman.md, CORDIC), so those
    iterations only add the sign as carry, as the model's floor does. Inputs are held in
    registers that are zero except when they are injected, OR-ed into the y adder's operand
    and into the last shift register, through an "iteration -1" whose other operands are
    reset: no load multiplexers. The magnitude's rounding half is added in the last
    iteration (x is no longer read), so magnitude = x >> guard with no adder.

    Input `i`: {x, y}, two transfers per pass (vector 0, then vector 1, which starts it);
    output `o`: {magnitude0, angle0, magnitude1, angle1} and `raw0`, `raw1` = magnitude *
    2**guard (an operand the datapath's MAC rounds by `guard` to the magnitude), valid
    `latency(iterations)` clocks after vector 1's transfer.
    """

    @staticmethod
    def latency(iterations):
        """Clocks from the accepting edge of vector 1 to the first clock of a valid output."""
        return 2 * iterations + 3

    @staticmethod
    def levels(width, iterations, guard):
        """Shift levels (level k shifts by 2**(k+1) on bit k of n): enough for n < 2**levels;
        a larger n shifts all of the |y'| < 2**(width + guard + 2) bits out."""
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
        # level k in the stage: P1 (behind the y adder) 0, P2 1, P3 2.., the x adder the last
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

        # data words need no power-on reset (each pass resets what it reads), which leaves
        # the flip-flops' reset pin to the pass's own resets
        x1, x2 = Signal(signed(xw), name="x1", reset_less=True), Signal(signed(xw), name="x2", reset_less=True)
        y1, y2 = Signal(signed(yw), name="y1", reset_less=True), Signal(signed(yw), name="y2", reset_less=True)
        z1, z2 = Signal(signed(ab), name="z1", reset_less=True), Signal(signed(ab), name="z2", reset_less=True)
        p = [Signal(xw, name=f"p{k}", reset_less=True) for k in (1, 2, 3)]      # (y' ^ sign) >> part of 2n
        sg = [Signal(name=f"sign{k}", reset_less=True) for k in (1, 2, 3)]      # its sign: the x adder's carry
        dy = Signal(reset_less=True)                    # sign of y2: the y and z adders' direction
        hx0, hx1 = Signal(signed(xw), name="hx0", reset_less=True), Signal(signed(xw), name="hx1", reset_less=True)
        hy0, hy1 = Signal(signed(yw), name="hy0", reset_less=True), Signal(signed(yw), name="hy1", reset_less=True)
        last = 2 * it + 2
        c = Signal(range(last + 1))      # tau + 2, tau = clocks from iteration 0 of vector 0
        busy, second = Signal(), Signal()
        n = [Signal(max(nl, 1), name=f"n{k}", reset_less=True) for k in range(4)]   # n + 1 of each stage's word

        # the atan ROM, read one clock ahead: the y adder at c runs iteration (c - 2) >> 1
        rom_init = [self.table[(a - 1) >> 1] if 1 <= a <= 2 * it else 0 for a in range(last + 1)]
        m.submodules.atan = rom = Memory(shape=signed(ab), depth=last + 1, init=rom_init,
                                         attrs={"ram_style": "block", "rom_style": "block"})
        rd = rom.read_port()
        m.d.comb += rd.addr.eq(c)

        load = self.i.valid & self.i.ready
        go = load & second
        inj = busy & (c >> 1 == 0)       # c = 0, 1: vector 0's and vector 1's iteration -1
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

        # inputs: hx1/hy1 take each transfer, hx0/hy0 the previous one; after vector 1 they
        # hand vector 0, then vector 1, then zeros to the injection points
        pl = self.i.payload
        with m.If(c0):
            m.d.sync += [hx1.eq(0), hy1.eq(0)]
        with m.Elif(load):
            m.d.sync += [hx1.eq(pl.x << g), hy1.eq(pl.y << (g - 1))]
        with m.If(load | inj):
            m.d.sync += hy0.eq(hy1)
        rnd = busy & ((c == 2 * it - 1) | (c == 2 * it)) if masked else Const(0)
        with m.If(rnd):                  # the magnitude's rounding half, in the last x add
            m.d.sync += hx0.eq(1 << (g - 1))
        with m.Elif(load | inj | (busy & (c == 2 * it + 1))):
            m.d.sync += hx0.eq(hx1)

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

        # the shift pipeline and the x adder: x += d (y' >> 2n)
        fold = (ynew ^ s.replicate(yw))[:xw]
        m.d.sync += [p[0].eq(shift(fold, stage[0], n[0])), sg[0].eq(s),
                     p[1].eq(shift(p[0], stage[1], n[1])), sg[1].eq(sg[0]),
                     p[2].eq(shift(p[1], stage[2], n[2]) | hx0), sg[2].eq(sg[1])]
        mask = c >= 2 ** (nl + 1) if masked else Const(0)
        with m.If(~busy | mask):
            m.d.sync += p[0].eq(0)
        with m.If(~busy):
            m.d.sync += p[1].eq(0)
        with m.If(inj):
            m.d.sync += sg[2].eq(0)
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
        if masked:
            mag0, mag1 = x2[g:], x1[g:]
        else:
            rh = 1 << (g - 1)
            mag0, mag1 = (x2 + rh) >> g, (x1 + rh) >> g
        m.d.comb += [q.magnitude0.eq(mag0), q.magnitude1.eq(mag1),
                     q.raw0.eq(Cat(Const(0, g), q.magnitude0)),
                     q.raw1.eq(Cat(Const(0, g), q.magnitude1)),
                     q.angle0.eq(z2), q.angle1.eq(z1)]
        return m
