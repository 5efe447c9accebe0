"""The byte path to the PC with the Kalman option: the relay's own receive step
(IMURelay._receive_into: good bytes into the FIFO, the rest counted), SyncFIFOBuffered and
FrameBoundaryMerge, with an arbitrary receiver, attitude source and PC transmitter.

Proved: every IMU byte stored comes out of the FIFO once, in order (a symbolic index,
AnyConst, picks the byte followed); every byte the receiver offered is stored or counted
in `imu_overflows`; every PC byte is exactly one IMU byte or one forwarded attitude byte;
attitude bytes go out in whole frames, each starting at a frame start of the source, only
when every stored IMU byte has gone out and the last one ended a frame (one attitude frame
per such gap), an offered first byte staying ahead of IMU bytes stored meanwhile; an attitude
frame that cannot go out is consumed whole and counted; `att_sent`, `att_dropped` count
frames; `o` keeps the stream rules (an offered byte stays, unchanged, until taken).
Environment: the framer's frame-end pulse comes in the clock after a stored byte (as in the
relay, where it is the rising edge of the framer's valid), never together with the next
stored byte (bytes from a UART are >= 160 clocks apart); the attitude source follows the
stream rules (valid held until taken, payload stable).
"""
import types

from amaranth.asserts import AnyConst, AnySeq
from amaranth.hdl import Assert, Assume, Cover, Elaboratable, Module, Mux, ResetSignal, Signal
from amaranth.lib import fifo, stream

from ..layouts import RxByte
from ..pc_merge import FrameBoundaryMerge
from ..relay import IMURelay
from . import Internals

__all__ = ["PCPathHarness"]


class PCPathHarness(Elaboratable):
    def __init__(self, fifo_depth=4, frame_len=3, merge_cls=FrameBoundaryMerge,
                 receive_into=IMURelay._receive_into, invariants=True):
        self.fifo_depth, self.frame_len = fifo_depth, frame_len
        self.merge_cls, self.receive_into = merge_cls, receive_into
        self.invariants = invariants

    def elaborate(self, platform):
        m = Module()
        L = self.frame_len
        m.d.comb += Assume(~ResetSignal())
        m.submodules.fifo = buf = fifo.SyncFIFOBuffered(width=8, depth=self.fifo_depth)
        merge = self.merge_cls(frame_len=L)
        internal = Internals(merge)
        m.submodules.merge = internal.frag

        # the receiver: arbitrary items on arbitrary cycles
        rx = types.SimpleNamespace(o=stream.Signature(RxByte).create())
        m.d.comb += [rx.o.valid.eq(AnySeq(1)), rx.o.payload.eq(AnySeq(len(rx.o.payload.as_value())))]
        errors, overflows = Signal(16), Signal(16)
        stored = self.receive_into(None, m, rx, buf, errors, overflows)

        # the framer's frame-end pulse, one clock after a stored byte, and the merge's inputs
        was_stored = Signal()
        m.d.sync += was_stored.eq(stored)
        frame_end = Signal()
        m.d.comb += [frame_end.eq(AnySeq(1) & was_stored),
                     Assume(~(frame_end & rx.o.valid))]
        m.d.comb += [merge.frame_end.eq(frame_end), merge.imu_byte.eq(stored)]
        m.d.comb += [merge.imu.valid.eq(buf.r_stream.valid), merge.imu.payload.eq(buf.r_stream.payload),
                     buf.r_stream.ready.eq(merge.imu.ready)]
        att_valid, att_data, ready = AnySeq(1), AnySeq(8), AnySeq(1)
        m.d.comb += [merge.att.valid.eq(att_valid), merge.att.payload.eq(att_data),
                     merge.o.ready.eq(ready)]
        apv, apr, app = Signal(), Signal(), Signal(8)
        m.d.sync += [apv.eq(att_valid), apr.eq(merge.att.ready), app.eq(att_data)]
        with m.If(apv & ~apr):
            m.d.comb += Assume(att_valid & (att_data == app))

        imu_x = merge.imu.valid & merge.imu.ready          # a byte out of the FIFO
        att_x = att_valid & merge.att.ready                # a byte out of the source
        o_x = merge.o.valid & ready                        # a byte to the PC
        bad = rx.o.payload.framing_error | rx.o.payload.brk

        # every offered good byte is stored or counted
        n_offer, n_in, n_out, prev_ovf = Signal(16), Signal(16), Signal(16), Signal(16)
        m.d.sync += [n_offer.eq(n_offer + (rx.o.valid & ~bad)), n_in.eq(n_in + stored),
                     n_out.eq(n_out + imu_x), prev_ovf.eq(overflows)]
        m.d.comb += Assert((n_offer == n_in + overflows) | (overflows == 0xFFFF))

        # order: the idx-th stored byte is the idx-th byte out
        idx = AnyConst(6)
        held, taken_in = Signal(8), Signal()
        with m.If(stored & (n_in == idx)):
            m.d.sync += [held.eq(buf.w_data), taken_in.eq(1)]
        with m.If(imu_x & (n_out == idx)):
            m.d.comb += Assert(taken_in & (merge.imu.payload == held))
        m.d.comb += Assert(n_out <= n_in)
        m.d.comb += Assert(n_in - n_out <= self.fifo_depth)

        # every PC byte is one IMU byte or one forwarded attitude byte, unchanged
        fwd = att_x & o_x & ~imu_x       # (a discarded attitude byte may go with an IMU byte)
        m.d.comb += Assert(o_x == (imu_x | fwd))
        with m.If(imu_x):
            m.d.comb += Assert(o_x & (merge.o.payload == merge.imu.payload))
        with m.If(fwd):
            m.d.comb += Assert(merge.o.payload == att_data)

        # attitude frames: whole, from a source frame start, only between IMU frames
        apos = Signal(range(L))          # position in the source's frame
        run = Signal(range(L))           # attitude bytes of the current frame already sent
        ended = Signal()                 # the last stored byte ended a frame, no frame begun since
        # a frame may begin: the FIFO is empty and its last byte ended a frame
        start_ok = ended & (n_out == n_in) & (apos == 0) & (run == 0)
        held = Signal()                  # a first byte offered when it could begin, not yet taken
        m.d.sync += held.eq(merge.o.valid & ~ready & (start_ok | held) & (run == 0))
        with m.If(frame_end):
            m.d.sync += ended.eq(1)
        with m.Elif(stored | (merge.o.valid & start_ok & ~held)):
            m.d.sync += ended.eq(0)
        with m.If(att_x):
            m.d.sync += apos.eq(apos + 1 if L > 1 else 0)
            with m.If(apos == L - 1):
                m.d.sync += apos.eq(0)
        with m.If(fwd):
            m.d.sync += run.eq(run + 1 if L > 1 else 0)
            with m.If(run == L - 1):
                m.d.sync += run.eq(0)
            with m.If(run == 0):
                m.d.comb += Assert(start_ok | held)
        with m.If(att_x & ~fwd):
            m.d.comb += Assert(run == 0)                 # never drops part of a sent frame
        with m.If(imu_x):                                # no IMU byte inside an attitude
            m.d.comb += Assert((run == 0) & ~held)       # frame, nor instead of its first byte

        # the stream rules on the PC side: an offered byte stays, unchanged, until taken
        opv, opr, opp = Signal(), Signal(), Signal(8)
        m.d.sync += [opv.eq(merge.o.valid), opr.eq(ready), opp.eq(merge.o.payload)]
        with m.If(opv & ~opr):
            m.d.comb += Assert(merge.o.valid & (merge.o.payload == opp))

        # frame counters
        sent_prev, drop_prev = Signal(16), Signal(16)
        m.d.sync += [sent_prev.eq(merge.att_sent), drop_prev.eq(merge.att_dropped)]
        d_start, d_drop = Signal(), Signal()
        m.d.sync += [d_start.eq(fwd & (run == 0)), d_drop.eq(att_x & ~fwd & (apos == 0))]
        m.d.comb += [Assert(merge.att_sent == sent_prev + d_start),
                     Assert(merge.att_dropped == drop_prev + d_drop)]

        if self.invariants:
            left, drain, gap = internal["left"], internal["drain"], internal["gap"]
            m.d.comb += [Assert(left == Mux(held, L, (L - run) % L)), Assert(gap == ended)]
            with m.If(drain != 0):
                m.d.comb += Assert((drain == (L - apos) % L) & (left == 0))
            with m.If((left == 0) & (drain == 0)):
                m.d.comb += Assert(apos == 0)
            m.d.comb += Assert(taken_in == (n_in > idx))

        # non-vacuity: a whole attitude frame sent after an IMU frame end, then an IMU byte;
        # a frame dropped; a full FIFO that counted a lost byte;
        after = Signal()
        with m.If(fwd & (run == L - 1)):
            m.d.sync += after.eq(1)
        # an attitude first byte held while an IMU byte was stored, then sent before it
        m.d.comb += [Cover(after & imu_x & (n_out == 2)), Cover(d_drop),
                     Cover((overflows != 0) & imu_x & (n_out == idx) & (idx == 3)),
                     Cover(fwd & (run == 0) & held & (n_in != n_out))]
        return m
