"""8N1 UART receiver and transmitter with a fractional (NCO) bit-rate generator.

Both cores derive their bit rate from a phase accumulator: every clock it adds
`nco_increment` to an `nco_width`-bit register and a carry out is one bit tick.
The accumulator is the smallest one whose rate error is below 0.05 % (the
guarantee is < 0.1 %) for any clock of at least 16 x the baud rate.
"""
import math

from amaranth import Cat, Module, Mux, Signal
from amaranth.lib import cdc, stream, wiring
from amaranth.lib.wiring import In, Out

from .checks import MIN_OVERSAMPLING, ParameterError, check_integer, check_rate
from .layouts import RxByte
from .lib import HeldOutput, saturating_increment

__all__ = ["MIN_OVERSAMPLING", "MAX_RATE_ERROR", "nco_params", "UARTReceiver", "UARTTransmitter"]

MAX_RATE_ERROR = 1e-3       # guaranteed bound on |achieved / asked - 1|
_RATE_TARGET = 5e-4         # what nco_params aims for, leaving float rounding far away


def nco_params(clk_freq, baud, *, round_up=False):
    """Return (width, increment) of the smallest phase accumulator for `baud`.

    The achieved rate is clk_freq * increment / 2**width. With `round_up` the
    increment is rounded up, so the rate is never below `baud` (a transmitter that
    must keep up with a sender of the same nominal rate).
    """
    clk_freq, baud = check_rate(clk_freq, baud)
    ratio = baud / clk_freq
    for width in range(4, 80):
        exact = ratio * (1 << width)
        inc = math.ceil(exact) if round_up else max(1, round(exact))
        if abs(inc / exact - 1) < _RATE_TARGET:
            return width, inc
    raise ParameterError(f"no phase accumulator fits {baud:g} baud at {clk_freq:g} Hz")


class _NCO:
    """Phase accumulator; `tick` is the carry out of the previous clock's addition: registered,
    so that the accumulator's carry chain ends at a flip-flop instead of running on into the
    user's control logic (on iCE40 the chain is the slowest path of the receiver). The tick
    comes one clock late, so the user loads the accumulator one increment further on to keep
    the tick times. The accumulator has no reset: both cores reload it whenever idle, and
    without one Yosys puts the load on the flip-flops' set/reset pins, not in the sum LUTs,
    and nextpnr keeps the carry chain in one piece."""

    def __init__(self, width, increment):
        self.acc = Signal(width, reset_less=True)
        self.tick = Signal()
        self.next = Signal(width)
        self._inc = increment

    def elaborate(self, m):
        total = Signal(len(self.acc) + 1)
        m.d.comb += [total.eq(self.acc + self._inc), self.next.eq(total[:-1])]
        m.d.sync += self.tick.eq(total[-1])


class UARTReceiver(wiring.Component):
    """8N1 receiver.

    Input stage: a 2-FF `amaranth.lib.cdc.FFSynchronizer` (the platform marks its flops, e.g.
    ASYNC_REG on Xilinx), then a 3-sample majority filter (a one-clock
    spike never reaches the bit logic). A falling edge on an idle line starts a
    frame; the start bit is re-checked at its middle (a short low glitch yields no
    byte). Data bits are sampled at mid-bit. At the middle of the stop bit the byte
    is delivered and the receiver re-arms at once for the next start edge, so a
    slightly fast sender's back-to-back frames are not lost. Samples fall in the clock
    just before mid-bit; a stop bit that reads low there gets a second look one clock
    later, which centres the tolerance window for fast and slow senders alike.

    `o` carries one `RxByte` per frame and honours `ready`: `valid` stays high
    with a stable payload until taken. A frame that completes while the previous
    byte is still waiting is lost: it is counted in `overruns` (saturating) and the
    next delivered byte has `overrun` set. A stop bit sampled low gives
    `framing_error`; then the receiver waits for the line to go high. A line low
    through the whole frame and half a bit beyond (at least one frame time) is a
    break: one payload with `brk` set and data 0, then wait for idle.
    """

    def __init__(self, clk_freq, baud, *, overrun_width=8):
        self.clk_freq, self.baud = check_rate(clk_freq, baud)
        check_integer("overrun_width", overrun_width, 1)
        self.nco_width, self.nco_increment = nco_params(clk_freq, baud)
        self.achieved_baud = self.clk_freq * self.nco_increment / (1 << self.nco_width)
        # Phase loaded while idle. With the input pipeline (2 sync FFs, majority, start
        # detection) the carries then sample each bit in the clock just before its
        # middle; the stop bit also gets a second look one clock later.
        # The tick is registered (one clock late), so the load is one increment further on.
        half = round((self.clk_freq / self.baud / 2 - 1) * self.nco_increment)
        self.nco_load = (1 << self.nco_width) - half + self.nco_increment
        super().__init__({
            "rx": In(1, init=1),
            "o": Out(stream.Signature(RxByte)),
            "overruns": Out(overrun_width),
        })

    def elaborate(self, platform):
        m = Module()

        # Reset like the rest of the receiver (to the idle level), so a reset behaves as it
        # always has: the line reads idle for the two synchronizer clocks after it.
        sync1 = Signal(init=1)
        m.submodules.rx_sync = cdc.FFSynchronizer(self.rx, sync1, init=1, reset_less=False)
        hist1 = Signal(init=1)
        hist2 = Signal(init=1)
        m.d.sync += [hist1.eq(sync1), hist2.eq(hist1)]
        line = Signal()
        m.d.comb += line.eq((sync1 & hist1) | (sync1 & hist2) | (hist1 & hist2))

        nco = _NCO(self.nco_width, self.nco_increment)
        nco.elaborate(m)

        # 0: idle; 1: start bit; 2..9: data bits; 10: stop bit; 11: second look at the
        # stop bit one clock later; 12: break check half a bit after the frame's end
        bitno = Signal(range(13))
        wait_idle = Signal()
        shreg = Signal(8)

        deliver = Signal()
        framing_error = Signal()
        brk = Signal()

        with m.If(bitno == 0):
            m.d.sync += nco.acc.eq(self.nco_load)
            with m.If(line):
                m.d.sync += wait_idle.eq(0)
            with m.Elif(~wait_idle):
                m.d.sync += bitno.eq(1)
        with m.Else():
            m.d.sync += nco.acc.eq(nco.next)
            with m.If(bitno == 11):
                with m.If(line):
                    m.d.comb += deliver.eq(1)
                    m.d.sync += bitno.eq(0)
                with m.Elif(shreg != 0):
                    m.d.comb += [deliver.eq(1), framing_error.eq(1)]
                    m.d.sync += [bitno.eq(0), wait_idle.eq(1)]
                with m.Else():
                    m.d.sync += bitno.eq(12)
            with m.Elif(nco.tick):
                m.d.sync += bitno.eq(bitno + 1)
                with m.If(bitno <= 9):
                    m.d.sync += shreg.eq(Cat(shreg[1:], line))
                with m.If(bitno == 1):
                    with m.If(line):                    # start bit was a glitch
                        m.d.sync += bitno.eq(0)
                with m.Elif(bitno == 10):
                    with m.If(line):                    # re-arm at once for the next start
                        m.d.comb += deliver.eq(1)
                        m.d.sync += bitno.eq(0)
                with m.Elif(bitno == 12):
                    m.d.comb += [deliver.eq(1), framing_error.eq(line), brk.eq(~line)]
                    m.d.sync += [bitno.eq(0), wait_idle.eq(1)]

        lost = Signal()
        out = HeldOutput(m, self.o)
        with m.If(deliver):
            with m.If(out.free):
                out.load(data=shreg, framing_error=framing_error, brk=brk, overrun=lost)
                m.d.sync += lost.eq(0)
            with m.Else():
                m.d.sync += lost.eq(1)
                saturating_increment(m, self.overruns)
        return m


class UARTTransmitter(wiring.Component):
    """8N1 transmitter.

    `i` is taken at once when the line is idle (the bit clock restarts), or at
    the end of the stop bit, so frames follow each other with exactly one stop bit. The increment is rounded
    up: the transmitter is never slower than its nominal rate, and a relay fed by a
    sender of the same nominal rate cannot fall behind. `busy` is high from the
    start bit to the end of the stop bit.
    """

    i: In(stream.Signature(8))
    tx: Out(1, init=1)
    busy: Out(1)

    def __init__(self, clk_freq, baud):
        self.clk_freq, self.baud = check_rate(clk_freq, baud)
        self.nco_width, self.nco_increment = nco_params(clk_freq, baud, round_up=True)
        self.achieved_baud = self.clk_freq * self.nco_increment / (1 << self.nco_width)
        super().__init__()

    def elaborate(self, platform):
        m = Module()
        # Registered tick (see _NCO), so the carry chain does not run on into `i.ready`
        # and the feeding FIFO; the start loads one increment, not 0, to keep bit times.
        nco = _NCO(self.nco_width, self.nco_increment)
        nco.elaborate(m)

        # counts down from 10 at the start bit; 1 = in the stop bit, 0 = idle
        left = Signal(range(11))
        shreg = Signal(9, init=0x1FF)
        idle = left == 0
        m.d.comb += [self.tx.eq(shreg[0]),
                     self.busy.eq(~idle),
                     self.i.ready.eq(idle | (nco.tick & (left == 1)))]
        # an idle line starts a frame at once, with a fresh bit period; until then the
        # accumulator holds (its value is unused while idle), so an idle transmitter is a fixed
        # state and a simulator may skip the time between bytes (sim/verilator_board.cpp, which
        # also needs the sum to stay the one `total` signal: hence the Mux, not an Elif).
        # Holding costs no LUT on xc2vp (a clock enable); reloading every idle clock cost 16.
        with m.If(idle & self.i.valid):
            m.d.sync += [nco.acc.eq(self.nco_increment), nco.tick.eq(0)]
        with m.Else():
            m.d.sync += nco.acc.eq(Mux(idle, nco.acc, nco.next))
        with m.If(self.i.valid & self.i.ready):
            m.d.sync += [shreg.eq(Cat(0, self.i.payload)), left.eq(10)]
        with m.Elif(nco.tick & (left != 0)):
            m.d.sync += [shreg.eq(Cat(shreg[1:], 1)), left.eq(left - 1)]
        return m
