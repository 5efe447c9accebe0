"""SerialDivider: the Kalman datapath's restoring divider, one quotient bit per clock."""
from amaranth import Cat, Const, Module, Mux, Signal, signed, unsigned
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

__all__ = ["SerialDivider"]


class SerialDivider(wiring.Component):
    """|trunc(num * 2**frac / den)| for den > 0 and its sign, one quotient bit per clock
    (restoring, one subtractor, which also forms |num| in the clock after `start`); |num| >= den
    saturates to 2**frac - 1, and so does den <= 0 (as in the model: a diverged covariance
    gives one; den is signed, so 2 rem - den >= 0 at the first step). `done` frac + 3 clocks
    after `start`. The sign is not applied here: the datapath's accumulate adder does it
    (gateware.kalman_compiler: a DivOut operand flips its op's add/subtract)."""

    def __init__(self, frac, width):
        self.frac, self.width = frac, width
        super().__init__({"start": In(1), "num": In(signed(width)), "den": In(signed(width)),
                          "quotient": Out(unsigned(frac)), "negative": Out(1), "done": Out(1)})

    def elaborate(self, platform):
        m = Module()
        w = self.width
        # no reset on the remainder: its sync reset pin clears it at `start`, for free
        rem, lsb = Signal(w, reset_less=True), Signal(reset_less=True)
        den, quo = Signal(signed(w)), self.quotient
        first, over, busy = Signal(), Signal(), Signal()
        cnt = Signal(range(self.frac + 1))
        nreg, load = Signal(signed(w)), Signal()
        # One subtractor for both jobs. Steps: 2 rem - den (the first compares |num| itself,
        # its low bit shifted back in). The clock after `start` (rem = 0): |num| >> 1, as
        # 0 - (num >> 1) - lsb(num) for num < 0 and 0 - ~(num >> 1) - 1 for num >= 0; the
        # extra low bit below both operands is the variable borrow. The subtrahend's
        # multiplexer sits in the carry chain's LUTs, the minuend stays a plain register
        # (the carry multiplexers take it as is), and the remainder has no separate load
        # path: no magnitude adder of its own (docs/BENCHMARKS.md, issue 12).
        s = nreg[-1]
        sub = Mux(load, (nreg >> 1).as_unsigned() ^ (~s).replicate(w), den.as_unsigned())
        borrow = load & (~s | nreg[0])
        rem2 = Cat(lsb, rem)
        diff = Signal(signed(w + 3))
        m.d.comb += diff.eq(Cat(Const(0, 1), rem2) - Cat(borrow, sub).as_signed())
        ge = ~diff[-1]
        with m.If(self.start):                  # the operands straight from the read ports
            m.d.sync += [nreg.eq(self.num), den.eq(self.den), load.eq(1), busy.eq(0),
                         self.done.eq(0), rem.eq(0), lsb.eq(0)]
        with m.Elif(load):                      # |num|: rem its high bits, lsb its low one
            m.d.sync += [rem.eq(diff[1:]), lsb.eq(nreg[0]), self.negative.eq(s), load.eq(0),
                         first.eq(1), cnt.eq(0), busy.eq(1)]
        with m.Elif(busy):
            m.d.sync += [rem.eq(Mux(ge, diff[1:], rem2)), lsb.eq(0), first.eq(0),
                         cnt.eq(cnt + 1)]
            with m.If(first):
                m.d.sync += over.eq(ge)
            with m.Else():
                m.d.sync += quo.eq(Cat(ge | over, quo))
            with m.If(cnt == self.frac):
                m.d.sync += [busy.eq(0), self.done.eq(1)]
        return m
