"""AttitudeSerializer: one attitude result -> the 15 bytes of protocol.attitude, CRC in hardware."""
from amaranth import Cat, Const, Module, Mux, Signal, Value
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

from protocol.attitude import ATT_END, ATT_LEN, ATT_START

from .layouts import AttitudeResult

__all__ = ["AttitudeSerializer", "REFILL_CLOCKS", "crc16_ccitt_byte"]

REFILL_CLOCKS = 16      # a byte is ready at most this many clocks after the one before it was taken


def crc16_ccitt_byte(m, crc, byte):
    """CRC-16/CCITT-FALSE after one more byte, combinational; one signal per bit step keeps
    the expression linear in size."""
    c = crc ^ (byte << 8)
    for k in range(8):
        nxt = Signal(16, name=f"crc16_{k}")
        m.d.comb += nxt.eq(Mux(c[15], (c << 1) ^ 0x1021, c << 1))
        c = nxt
    return c


class AttitudeSerializer(wiring.Component):
    """`i`: AttitudeResult stream (taken when the previous frame is out); `o`: byte stream
    ('K', counter, pitch, roll, biases big-endian, status, CRC-16 over bytes 1..11, 'Z').

    The 'K' is offered the clock after the result is taken, the first body byte waiting
    behind it. The other bytes pass through a shift chain a bit per clock into that next-byte
    register, and the CRC takes the body's bits on their way out of it (a one-bit step): no
    15-way byte multiplexer and no byte-wide CRC network (docs/BENCHMARKS.md, issue 12). The
    next byte is ready at most REFILL_CLOCKS clocks after the previous take (8, and 16 for
    the first CRC byte, which waits for the CRC of the status byte), so `o.valid` stays high
    from the 'K' to the 'Z' for a consumer that takes bytes more than REFILL_CLOCKS clocks
    apart, as a UART here does (>= 160 clocks per byte, clk/baud >= 16; the 'K' may go at
    once). A faster consumer gets the same bytes with `o.valid` low between some of them:
    FrameBoundaryMerge drains a dropped frame so (the IMU bytes have `o` meanwhile), but the
    frames it sends go to the PC UART."""

    def __init__(self):
        super().__init__({"i": In(stream.Signature(AttitudeResult)), "o": Out(stream.Signature(8))})

    def elaborate(self, platform):
        m = Module()
        res = self.i.payload
        body = [Cat(Value.cast(res.counter)[8:15], Const(0, 1)), Value.cast(res.counter)[0:8]]
        for field in ("pitch", "roll", "pitch_bias", "roll_bias"):
            f = Value.cast(res[field])
            body += [f[8:16], f[0:8]]
        body.append(res.status)
        n_body = len(body)
        # data registers without reset: their sync reset pin then loads the constants
        # ('K', the CRC's init), which otherwise take a LUT input each
        rest = Signal(8 * (n_body - 1), reset_less=True)   # bytes 2.., MSB first
        nxt = Signal(8, reset_less=True)     # the byte after the one on offer
        ob = Signal(8, reset_less=True)      # the byte on offer
        crc = Signal(16, reset_less=True)
        busy, have, full = Signal(), Signal(), Signal()
        # refills of `nxt` done, as a thermometer (done[k]: more than k), so that each phase
        # is one or two flip-flops, not a counter's compare: 0..9 bring bytes 2..11 from
        # `rest`; 10 only steps the CRC over byte 11; 11 and 12 bring the CRC, 13 the 'Z'
        done = Signal(ATT_LEN - 1, reset_less=True)
        bit = Signal(8, reset_less=True)     # one-hot: the bit of the byte being refilled
        m.d.comb += [self.o.valid.eq(have), self.o.payload.eq(ob), self.i.ready.eq(~busy)]

        from_rest = ~done[n_body - 2]
        all_done = done[-1]
        z_bit = Cat(b & ((ATT_END >> (7 - k)) & 1) for k, b in enumerate(bit)).any()
        with m.If(busy & ~full & ~all_done):        # refill `nxt`, a bit per clock, MSB first
            m.d.sync += [nxt.eq(Cat(Mux(from_rest, rest[-1],
                                        Mux(done[-2], z_bit, crc[15])), nxt[:7])),
                         bit.eq(bit.rotate_left(1))]
            with m.If(bit[7]):
                m.d.sync += done.eq(Cat(1, done[:-1]))
                with m.If(from_rest | done[n_body - 1]):    # not after the CRC-only pass
                    m.d.sync += full.eq(1)
            with m.If(from_rest):
                m.d.sync += rest.eq(rest << 1)
            # the body's bits as they leave `nxt`: a CRC step each; then a plain shift
            # brings the CRC out
            fb = (crc[15] ^ nxt[7]) & ~done[n_body - 1]
            m.d.sync += crc.eq((crc << 1) ^ (fb.replicate(16) & 0x1021))
        with m.If(self.o.valid & self.o.ready):
            m.d.sync += have.eq(0)
            with m.If(~full & all_done):                    # that was the 'Z'
                m.d.sync += busy.eq(0)
        with m.If(full & (~have | self.o.ready)):
            m.d.sync += [ob.eq(nxt), have.eq(1), full.eq(0)]
        with m.If(self.i.valid & self.i.ready):
            m.d.sync += [ob.eq(ATT_START), nxt.eq(body[0]), have.eq(1), busy.eq(1), full.eq(1),
                         done.eq(0), bit.eq(1), crc.eq(0xFFFF),
                         rest.eq(Cat(*reversed(body[1:])))]
        return m
