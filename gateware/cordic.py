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
    """Two independent vectoring CORDICs sharing one shifter and one adder set.

    Each iteration is split into two pipeline stages (shift, then add) and the two vectors
    take turns, so both results are ready 2 * iterations clocks after the second vector
    arrives. The vectors' words rotate through two register sets instead of being selected
    by lane multiplexers: the shifter always reads `front`, the adders always update `back`
    (the vector shifted the clock before) into `front`, and `back` takes `front`; an input
    vector enters `front` the same way, so loading is the same rotation. The atan table is a
    small ROM read one clock ahead. Input `i`: {x, y}, two transfers per pass (vector 0, then
    vector 1, which starts it); output `o`: {magnitude0, angle0, magnitude1, angle1} and
    `raw0`, `raw1` (the final x with its `guard` fraction bits: magnitude = round(raw /
    2**guard)); same arithmetic, bit for bit, as `CordicVectoring` on each vector.
    """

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
        iw, g, ab = self.width + 2 + self.guard, self.guard, self.angle_bits
        fx, bx = Signal(signed(iw), name="front_x"), Signal(signed(iw), name="back_x")
        fy, by = Signal(signed(iw + 1), name="front_y"), Signal(signed(iw + 1), name="back_y")
        fz, bz = Signal(signed(ab), name="front_z"), Signal(signed(ab), name="back_z")
        c = Signal(range(2 * self.iterations + 1))   # clock of the pass from 1, 0 at rest
        busy, second = Signal(), Signal()
        ys = Signal(signed(iw))      # back's y >> 2n, shifted last clock
        up = Signal()                # back's y < 0
        m.submodules.atan = rom = Memory(shape=signed(ab), depth=self.iterations, init=self.table,
                                         attrs={"ram_style": "block", "rom_style": "block"})
        rd = rom.read_port()
        at = rd.data                 # atan[n] of back's iteration n
        # the vector shifted at clock c is at iteration c // 2 (vector 0 starts one ahead)
        m.d.comb += rd.addr.eq(c[1:])
        rnd = 1 << (g - 1)
        m.d.comb += [
            self.i.ready.eq(~busy & ~self.o.valid),
            self.o.payload.raw0.eq(bx), self.o.payload.raw1.eq(fx),
            self.o.payload.magnitude0.eq((bx + rnd) >> g),
            self.o.payload.magnitude1.eq((fx + rnd) >> g),
            self.o.payload.angle0.eq(bz), self.o.payload.angle1.eq(fz),
        ]
        with m.If(self.o.valid & self.o.ready):
            m.d.sync += self.o.valid.eq(0)
        # the adders: back's iteration (x += |y| >> 2n, y = 2 (y -+ x), z +-= atan)
        xn, yn, zn = Signal(signed(iw)), Signal(signed(iw + 1)), Signal(signed(ab))
        m.d.comb += [xn.eq(bx + Mux(up, ~ys, ys) + up), yn.eq(by + Mux(up, bx, ~bx) + ~up),
                     zn.eq(bz + Mux(up, ~at, at) + up)]
        load = self.i.valid & self.i.ready
        p = self.i.payload
        with m.If(load | busy):
            # a loaded vector's iteration 0 shift is by 0 (c is 0 at rest): nothing special
            m.d.sync += [ys.eq(CordicVectoring._ashr(m, fy, Cat(Const(0, 1), c[1:]), "ys")[:iw]),
                         up.eq(fy[-1]), bx.eq(fx), by.eq(fy), bz.eq(fz),
                         fx.eq(Mux(load, p.x << g, xn)), fy.eq(Mux(load, p.y << g, yn << 1)),
                         fz.eq(Mux(load, 0, zn))]
        with m.If(load):
            m.d.sync += second.eq(~second)
            with m.If(second):
                m.d.sync += [c.eq(1), busy.eq(1)]
        with m.Elif(busy):
            m.d.sync += c.eq(c + 1)
            # the last add (vector 1, iteration iterations - 1) is this clock
            with m.If(c == 2 * self.iterations):
                m.d.sync += [busy.eq(0), c.eq(0), self.o.valid.eq(1)]
        return m
