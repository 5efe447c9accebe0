"""SerialDivider: the Kalman datapath's restoring divider, one quotient bit per clock."""
from amaranth import Cat, Module, Mux, Signal, signed, unsigned
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

__all__ = ["SerialDivider"]


class SerialDivider(wiring.Component):
    """|trunc(num * 2**frac / den)| for den > 0 and its sign, one quotient bit per clock
    (restoring, one subtractor); |num| >= den saturates to 2**frac - 1, and so does den <= 0
    (as in the model: a diverged covariance gives one; den is signed, so 2 rem - den >= 0 at
    the first step). `done` frac + 3 clocks after `start`. The sign is not applied here: the datapath's accumulate adder does it
    (gateware.kalman_compiler: a DivOut operand flips its op's add/subtract)."""

    def __init__(self, frac, width):
        self.frac, self.width = frac, width
        super().__init__({"start": In(1), "num": In(signed(width)), "den": In(signed(width)),
                          "quotient": Out(unsigned(frac)), "negative": Out(1), "done": Out(1)})

    def elaborate(self, platform):
        m = Module()
        w = self.width
        rem, den, quo = Signal(w), Signal(signed(w)), self.quotient
        lsb, first, over, busy = Signal(), Signal(), Signal(), Signal()
        cnt = Signal(range(self.frac + 1))
        # the first step compares |num| itself (its low bit shifted back in), later ones 2 rem
        rem2 = Cat(lsb, rem)
        diff = Signal(signed(w + 2))
        m.d.comb += diff.eq(rem2 - den)
        ge = ~diff[-1]
        nreg, load = Signal(signed(w)), Signal()
        with m.If(self.start):                  # the operands straight from the read ports
            m.d.sync += [nreg.eq(self.num), den.eq(self.den), load.eq(1), busy.eq(0),
                         self.done.eq(0)]
        with m.Elif(load):                      # |num| in its own clock: one carry chain
            s = nreg[-1]
            mag = Signal(w + 1)
            m.d.comb += mag.eq((nreg.as_unsigned() ^ s.replicate(w)) + s)
            m.d.sync += [rem.eq(mag[1:]), lsb.eq(mag[0]), self.negative.eq(s), load.eq(0),
                         first.eq(1), cnt.eq(0), busy.eq(1)]
        with m.Elif(busy):
            m.d.sync += [rem.eq(Mux(ge, diff, rem2)), lsb.eq(0), first.eq(0), cnt.eq(cnt + 1)]
            with m.If(first):
                m.d.sync += over.eq(ge)
            with m.Else():
                m.d.sync += quo.eq(Cat(ge | over, quo))
            with m.If(cnt == self.frac):
                m.d.sync += [busy.eq(0), self.done.eq(1)]
        return m
