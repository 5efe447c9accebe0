"""FrameBoundaryMerge alone: its output keeps the stream rules in every reachable state
(k-induction, with one invariant on its registers), whatever its inputs do within theirs. Both sources (`imu`, `att`) follow the
stream rules (valid held until taken, payload stable) and are otherwise arbitrary, as are
`frame_end`, `imu_byte` and `o.ready`. So the merge can be chained: the relay's status merge
takes the attitude merge's `o` as its `imu` input, and its own `o` keeps the rules too.
"""
from amaranth.asserts import AnySeq
from amaranth.hdl import Assert, Assume, Cover, Elaboratable, Module, ResetSignal, Signal

from ..pc_merge import FrameBoundaryMerge
from . import Internals

__all__ = ["MergeStreamHarness"]


class MergeStreamHarness(Elaboratable):
    def __init__(self, frame_len=3, drop=True, merge_cls=FrameBoundaryMerge):
        self.frame_len, self.drop, self.merge_cls = frame_len, drop, merge_cls

    def elaborate(self, platform):
        m = Module()
        m.d.comb += Assume(~ResetSignal())
        merge = self.merge_cls(frame_len=self.frame_len, drop=self.drop)
        internal = Internals(merge)
        m.submodules.merge = internal.frag
        # the one invariant induction needs: a frame is never sent and discarded at once
        m.d.comb += Assert(~((internal["left"] != 0) & (internal["drain"] != 0)))
        m.d.comb += [merge.frame_end.eq(AnySeq(1)), merge.imu_byte.eq(AnySeq(1)),
                     merge.o.ready.eq(AnySeq(1))]
        for port in (merge.imu, merge.att):               # sources within the stream rules
            m.d.comb += [port.valid.eq(AnySeq(1)), port.payload.eq(AnySeq(8))]
            pv, pr, pp = Signal(), Signal(), Signal(8)
            m.d.sync += [pv.eq(port.valid), pr.eq(port.ready), pp.eq(port.payload)]
            with m.If(pv & ~pr):
                m.d.comb += Assume(port.valid & (port.payload == pp))
        o = merge.o
        ov, orr, op = Signal(), Signal(), Signal(8)
        m.d.sync += [ov.eq(o.valid), orr.eq(o.ready), op.eq(o.payload)]
        with m.If(ov & ~orr):
            m.d.comb += Assert(o.valid & (o.payload == op))
        # non-vacuity: an attitude byte waits on o while an IMU byte waits on imu, then goes
        held = Signal()
        m.d.sync += held.eq(o.valid & ~o.ready & merge.att.valid & merge.imu.valid
                            & (o.payload == merge.att.payload))
        m.d.comb += Cover(held & o.ready & merge.att.ready)
        return m
