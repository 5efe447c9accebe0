"""Sequential CORDIC in vectoring mode: magnitude and atan2 of a vector, one iteration per clock."""
import math

from amaranth import Array, Const, Module, Mux, Signal, signed, unsigned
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
        y = Signal(signed(iw))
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
            # y < 0: rotate up (x -= y >> n, y += x >> n, z -= atan), else down; the
            # subtraction is an addition of the complement with the carry in set
            up = y[-1]
            xs, ys = self._ashr(m, x, n, "xs"), self._ashr(m, y, n, "ys")
            m.d.sync += [x.eq(x + Mux(up, ~ys, ys) + up), y.eq(y + Mux(up, xs, ~xs) + ~up),
                         z.eq(z + Mux(up, ~atan[n], atan[n]) + up)]
            m.d.sync += n.eq(n + 1)
            with m.If(n == self.iterations - 1):
                m.d.sync += [busy.eq(0), self.o.valid.eq(1)]
        return m


class CordicVectoringPair(wiring.Component):
    """Two independent vectoring CORDICs sharing one shifter pair and one adder set.

    Each iteration is split into two pipeline stages (shift, then add) and the two vectors
    take turns, so both results are ready after 2 * iterations + 2 clocks, as long as two
    sequential passes. The two vectors' words rotate through two register sets instead of
    being selected by lane multiplexers: the shifters always read `front`, the adders always
    update `back` (the vector shifted the clock before) into `front`, and `back` takes
    `front`. The atan table is a small ROM read one clock ahead. Input `i`: {x0, y0, x1, y1};
    output `o`: {magnitude0, angle0, magnitude1, angle1} and `raw0`, `raw1` (the final x with
    its `guard` fraction bits: magnitude = round(raw / 2**guard)); same arithmetic, bit for
    bit, as `CordicVectoring` on each vector.
    """

    def __init__(self, width=26, iterations=22, guard=3, angle_bits=32):
        CordicVectoring.check(width, iterations, guard, angle_bits)
        self.width, self.iterations, self.guard, self.angle_bits = width, iterations, guard, angle_bits
        self.table = atan_table(iterations, angle_bits)
        sw = signed(width)
        iw = width + 2 + guard
        super().__init__({
            "i": In(stream.Signature(data.StructLayout({"x0": sw, "y0": sw, "x1": sw, "y1": sw}))),
            "o": Out(stream.Signature(data.StructLayout({
                "magnitude0": unsigned(width + 1), "angle0": signed(angle_bits),
                "magnitude1": unsigned(width + 1), "angle1": signed(angle_bits),
                "raw0": signed(iw), "raw1": signed(iw)}))),
        })

    def elaborate(self, platform):
        m = Module()
        iw, g, ab = self.width + 2 + self.guard, self.guard, self.angle_bits
        fx, fy, fz = (Signal(signed(w), name=f"front_{v}") for v, w in (("x", iw), ("y", iw), ("z", ab)))
        bx, by, bz = (Signal(signed(w), name=f"back_{v}") for v, w in (("x", iw), ("y", iw), ("z", ab)))
        n = Signal(range(self.iterations + 1), init=self.iterations)   # atan[n] = 0 at rest
        ph = Signal()                # 0: front holds vector 0 (shifted this clock)
        busy = Signal()
        xs, ys = Signal(signed(iw)), Signal(signed(iw))
        up = Signal()
        m.submodules.atan = rom = Memory(shape=signed(ab), depth=self.iterations + 1,
                                         init=[*self.table, 0],
                                         attrs={"ram_style": "block", "rom_style": "block"})
        rd = rom.read_port()
        at = rd.data                 # atan[n] of the vector shifted last clock
        m.d.comb += rd.addr.eq(n)
        # at the end vector 1 was updated last, so it is in front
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
        p = self.i.payload
        # the adders: back +- the values shifted last clock (zero shifts on the first clock
        # leave back unchanged: x + 0 + 0, y + ~0 + 1, z + 0 + 0)
        xn, yn, zn = Signal(signed(iw)), Signal(signed(iw)), Signal(signed(ab))
        m.d.comb += [xn.eq(bx + Mux(up, ~ys, ys) + up), yn.eq(by + Mux(up, xs, ~xs) + ~up),
                     zn.eq(bz + Mux(up, ~at, at) + up)]
        with m.If(self.i.valid & self.i.ready):
            m.d.sync += [fx.eq(p.x0 << g), fy.eq(p.y0 << g), fz.eq(0),
                         bx.eq(p.x1 << g), by.eq(p.y1 << g), bz.eq(0),
                         xs.eq(0), ys.eq(0), up.eq(0), n.eq(0), ph.eq(0), busy.eq(1)]
        with m.Elif(busy):
            m.d.sync += [xs.eq(CordicVectoring._ashr(m, fx, n, "xs")),
                         ys.eq(CordicVectoring._ashr(m, fy, n, "ys")),
                         up.eq(fy[-1]), fx.eq(xn), fy.eq(yn), fz.eq(zn),
                         bx.eq(fx), by.eq(fy), bz.eq(fz), ph.eq(~ph)]
            with m.If(ph):
                m.d.sync += n.eq(n + 1)
            # the last add (vector 1, iteration iterations - 1) is this clock
            with m.If((n == self.iterations) & ~ph):
                m.d.sync += [busy.eq(0), self.o.valid.eq(1)]
        return m

