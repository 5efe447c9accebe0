"""CalibCommand: recognises calibration commands (protocol.calibration) on the pc_rx byte stream."""
from amaranth import Cat, Const, Module, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

from protocol.calibration import CAL_LEN, CAL_NIBBLE_BASE, CAL_START

from .layouts import CalibWrite, RxByte
from .lib import HeldOutput, saturating_increment

__all__ = ["CalibCommand", "crc8_expr"]


def crc8_expr(m, bits, c=None):
    """CRC-8/SMBUS (poly 0x07) register `c` (init 0) after `bits`, most significant bit first,
    unrolled; each step is its own signal so the expression stays linear in size."""
    c = Const(0, 8) if c is None else c
    for k in reversed(range(len(bits))):
        fb = bits[k] ^ c[7]
        nxt = Signal(8)
        m.d.comb += nxt.eq(Cat(fb, c[0] ^ fb, c[1] ^ fb, c[2:7]))
        c = nxt
    return c


class CalibCommand(wiring.Component):
    """Observer of received PC bytes. `i`: RxByte stream, always ready (connect the accepted
    transfers of the pc_rx UART, valid = rx.valid & rx.ready); `o`: CalibWrite stream, one per
    good command, valid held until taken (a good command that ends while the previous one is
    still on offer, even on the cycle it is taken, counts as bad); `good` and `bad` count
    commands (saturating at 255): bad = CRC mismatch or a command cut short by a foreign byte,
    a framing error, a break or an overrun. The bytes themselves still go to the IMU: the
    relay forwards everything."""

    i: In(stream.Signature(RxByte, always_ready=True))
    o: Out(stream.Signature(CalibWrite))
    good: Out(8)
    bad: Out(8)

    def elaborate(self, platform):
        m = Module()
        idx = Signal(range(CAL_LEN))          # nibbles received + 1; 0: waiting for '!'
        word = Signal(32)
        crc = Signal(8)
        out = HeldOutput(m, self.o)
        count = lambda ctr: saturating_increment(m, ctr)     # noqa: E731

        b = self.i.payload
        nibble_ok = b.data[4:8] == (CAL_NIBBLE_BASE >> 4)
        with m.If(self.i.valid):
            with m.If(b.framing_error | b.brk):
                with m.If(idx != 0):
                    count(self.bad)
                m.d.sync += idx.eq(0)
            with m.Elif(b.data == CAL_START):
                with m.If((idx != 0) & ~b.overrun):
                    count(self.bad)
                m.d.sync += [idx.eq(1), crc.eq(0)]
            with m.Elif((idx != 0) & nibble_ok & ~b.overrun):
                nxt = Cat(b.data[0:4], word[0:28])
                m.d.sync += [word.eq(nxt), idx.eq(idx + 1)]
                with m.If(idx <= 6):               # address and value nibbles: 4 CRC steps each
                    m.d.sync += crc.eq(crc8_expr(m, b.data[0:4], crc))
                with m.If(idx == CAL_LEN - 1):
                    m.d.sync += idx.eq(0)
                    with m.If((crc == nxt[0:8]) & ~self.o.valid):
                        out.load(addr=nxt[24:32], value=nxt[8:24])
                        count(self.good)
                    with m.Else():
                        count(self.bad)
            with m.Elif(idx != 0):
                count(self.bad)
                m.d.sync += idx.eq(0)
        return m
