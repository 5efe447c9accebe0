"""FrameBoundaryMerge: IMU bytes and the FPGA's attitude frames onto one PC link.

IMU bytes always win: one waiting is sent next, so none is ever dropped here, and one is
delayed at most by the rest of an attitude frame already offered. An attitude frame is
only started between IMU frames (a good frame has just ended and no IMU byte has come
since), and once its first byte is offered on `o` it goes out whole (`o` keeps the stream
rules: an offered byte stays until taken, even if an IMU byte arrives meanwhile; that IMU
byte waits in the FIFO), so the PC stream never holds an attitude byte inside an IMU frame.
An attitude frame that finds no such gap (an IMU byte has come since the last frame ended)
is discarded at once and counted, IMU bytes going on meanwhile, so the frame source never
waits for a gap that may come only after its sample is stale.

The same component carries the relay's status frames (`frame_len=STATUS_LEN`, `drop=False`):
a status frame that finds no gap waits for the next one instead of being discarded, and the
relay chains it after the attitude merge (its `imu` input is that merge's output). The status
merge sees an attitude frame as IMU bytes in flight, so it relies on the attitude source
offering a frame's bytes back to back (AttitudeSerializer keeps `o.valid` high through a
frame taken at a UART's pace, >= 160 clocks per byte; its bytes are ready within 16 clocks):
a source with a bubble inside a frame would let a status frame start in it. A frame drained
here may have bubbles (the serializer refills a byte in 8-16 clocks): `o` is the IMU's then.
"""
from amaranth import Module, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

from protocol.attitude import ATT_LEN

from .checks import check_integer
from .lib import saturating_increment

__all__ = ["FrameBoundaryMerge"]


class FrameBoundaryMerge(wiring.Component):
    """Ports: `imu` and `att` byte streams in, `o` byte stream out; `frame_end` (pulse: the
    IMU byte just stored ended a good frame), `imu_byte` (pulse: an IMU byte was stored);
    `att_sent`, `att_dropped` frame counters (16-bit, saturating).

    The one component with two stream inputs: they are named for what they carry, since the
    merge treats them differently (IMU bytes first, attitude frames whole or not at all)."""

    def __init__(self, frame_len=ATT_LEN, drop=True):
        self.frame_len = check_integer("frame_len", frame_len, 1)
        self.drop = bool(drop)
        super().__init__({
            "imu": In(stream.Signature(8)), "att": In(stream.Signature(8)),
            "o": Out(stream.Signature(8)),
            "frame_end": In(1), "imu_byte": In(1),
            "att_sent": Out(16), "att_dropped": Out(16),
        })

    def elaborate(self, platform):
        m = Module()
        gap = Signal()                  # between IMU frames: an attitude frame may start
        left = Signal(range(self.frame_len + 1))   # attitude bytes still to send (0: none)
        drain = Signal(range(self.frame_len + 1))  # attitude bytes still to discard
        with m.If(self.frame_end):
            m.d.sync += gap.eq(1)
        with m.Elif(self.imu_byte):
            m.d.sync += gap.eq(0)

        count = lambda ctr: saturating_increment(m, ctr)     # noqa: E731

        att_taken = self.att.valid & self.att.ready
        with m.If(drain != 0):                  # discarding a frame; IMU bytes go on
            wiring.connect(m, wiring.flipped(self.imu), wiring.flipped(self.o))
            m.d.comb += self.att.ready.eq(1)
            with m.If(att_taken):
                m.d.sync += drain.eq(drain - 1)
        with m.Elif(left != 0):                 # inside an attitude frame: finish it
            wiring.connect(m, wiring.flipped(self.att), wiring.flipped(self.o))
            with m.If(att_taken):
                m.d.sync += left.eq(left - 1)
                with m.If(left == self.frame_len):      # the held first byte went out
                    count(self.att_sent)
        with m.Elif(self.att.valid & ~gap & self.drop):    # it would split an IMU frame:
            wiring.connect(m, wiring.flipped(self.imu), wiring.flipped(self.o))   # discard it
            m.d.comb += self.att.ready.eq(1)
            m.d.sync += drain.eq(self.frame_len - 1)
            count(self.att_dropped)
        with m.Elif(self.imu.valid):
            wiring.connect(m, wiring.flipped(self.imu), wiring.flipped(self.o))
        with m.Elif(self.att.valid & gap):      # the first byte of a frame, in a gap
            wiring.connect(m, wiring.flipped(self.att), wiring.flipped(self.o))
            m.d.sync += gap.eq(0)
            with m.If(att_taken):
                m.d.sync += left.eq(self.frame_len - 1)
                count(self.att_sent)
            with m.Else():                      # offered: the frame is committed (stream rules)
                m.d.sync += left.eq(self.frame_len)
        return m
