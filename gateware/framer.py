"""Frame recovery on the IMU byte stream: gateware `Framer` and its Python twin `FramerModel`.

Rules (both classes implement exactly these):

* A *window* is the last FRAME_LEN (16) bytes received. It is *valid* when it decodes
  as a stock binary frame: 'A' first, 'Z' last, counter < COUNTER_MODULO (bit 15
  clear), every sample <= SAMPLE_MAX (high byte <= 3). That is `protocol.decode_frame`.
* The window is tested after every byte. Every valid window is accepted: counted in
  `good_frames` and emitted. Accepting overlapping windows is safe: in an unbroken run
  of frames no window other than the aligned ones is valid (an odd shift puts a sample
  high byte or 'Z' where 'A' must be; an even shift puts 'Z' or a sample high byte on
  a checked high-byte slot or on the trailer), so the extra acceptance can only happen
  next to corruption, and there it guarantees that a false candidate never hides the
  real frame that starts inside it: the first intact frame after garbage is always found.
  (A valid window can end inside an intact frame in two ways only: 14 bytes shaped like
  a frame head before a frame whose counter high byte is 'Z', e.g. a frame cut by two
  bytes before counters 0x5A00-0x5AFF; or a lone 'A' before a frame whose counter and
  first five sample low bytes are <= 3 and whose yaw low byte is 'Z'.)
* Lock: after an accepted frame the framer is *locked* and expects the next frame to
  end exactly FRAME_LEN bytes later. If the window at that byte is valid the frame is
  *in lock*; if not, that is one bad frame (`bad_frames` += 1) and lock is dropped; the
  framer then searches every byte until a valid window appears. A valid window that
  is not at the expected boundary (while searching, or overlapping the previous frame)
  is a resync (`resyncs` += 1, the first frame after reset included).
* Counter continuity is checked only for frames in lock: `missing` += (counter -
  previous - 1) mod COUNTER_MODULO. The first frame after reset or after a resync just
  sets the reference. A valid frame whose counter was damaged adds COUNTER_MODULO in all
  (its jump there and back); docs/protocol.md, `framer_missing`. `gap` is set on every frame that is not in lock or whose counter
  is not previous + 1 (mod 0x8000), i.e. whenever the sample does not continue the
  previous one.
* All counters are 16 bits and saturate at 0xFFFF.
"""
from collections import deque

from amaranth.hdl import Cat, Module, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

from protocol import (CHANNELS, COUNTER_MODULO, FRAME_END, FRAME_LEN, FRAME_START,
                      N_CHANNELS, SAMPLE_MAX, FrameError, decode_frame)
from .layouts import ImuSample
from .lib import HeldOutput, saturating_add, saturating_increment

__all__ = ["Framer", "FramerModel", "COUNTER_MAX"]

COUNTER_MAX = 0xFFFF        # all framer counters saturate here


def _below_power_of_two(value, limit):
    """`value < limit` for a power-of-two limit, as "the bits above are all zero": Yosys
    0.23 makes a `<` against a constant a carry chain, which on iCE40 was the framer's
    slowest path (into the enables of the payload and counters)."""
    assert limit & (limit - 1) == 0, limit
    high = value[(limit - 1).bit_length():]
    return ~high.any() if len(high) else 1


def _sat_add(a, b):
    return min(a + b, COUNTER_MAX)


class FramerModel:
    """Bit-exact Python reference of `Framer` (consumer always ready, so no drops).

    `frames` lists (end_index, counter, samples, gap) per accepted frame, end_index
    being the stream index of the frame's last byte.
    """

    def __init__(self):
        self.window = deque(maxlen=FRAME_LEN)
        self.index = -1
        self.locked = False
        self.phase = 0            # bytes since the last accepted frame's last byte, minus 1
        self.reference = 0
        self.good_frames = self.bad_frames = self.missing = self.resyncs = 0
        self.frames = []

    def counts(self):
        return dict(good_frames=self.good_frames, bad_frames=self.bad_frames,
                    missing=self.missing, resyncs=self.resyncs)

    def _valid(self):
        w = self.window
        if len(w) < FRAME_LEN or w[0] != FRAME_START or w[-1] != FRAME_END:
            return None
        try:
            return decode_frame(bytes(w))
        except FrameError:
            return None

    def push(self, byte):
        self.window.append(byte)
        self.index += 1
        frame = self._valid()
        at_boundary = self.locked and self.phase == FRAME_LEN - 1
        if frame is None:
            if at_boundary:
                self.bad_frames = _sat_add(self.bad_frames, 1)
                self.locked = False
            elif self.locked:
                self.phase += 1
            return None
        counter, samples = frame
        if at_boundary:
            skipped = (counter - self.reference - 1) % COUNTER_MODULO
            self.missing = _sat_add(self.missing, skipped)
            gap = skipped != 0
        else:
            self.resyncs = _sat_add(self.resyncs, 1)
            gap = True
        self.good_frames = _sat_add(self.good_frames, 1)
        self.locked, self.phase, self.reference = True, 0, counter
        record = (self.index, counter, samples, gap)
        self.frames.append(record)
        return record

    def feed(self, data):
        for b in data:
            self.push(b)
        return self


class Framer(wiring.Component):
    """Observes the IMU byte stream and emits each good frame as an `ImuSample`.

    Ports:
      i            byte stream, always ready (an observer: the framer never back-pressures
                   the byte path it watches; connect the transfers it should see).
      o            one `ImuSample` per accepted frame. If the previous sample has not
                   been taken when a new frame is accepted, the new one is not emitted
                   and `dropped` counts it (the stream payload stays stable).
      good_frames, bad_frames, missing, resyncs, dropped
                   16-bit saturating counters; definitions in the module docstring.

    The window is a 16 x 8 shift register tested one cycle after each byte, so bytes
    may arrive on every cycle. Cost: 128 window FFs, 76 payload FFs, five counters and
    about 60 bits of comparison; Yosys 0.23 synth_ice40: 191 LUT4, 306 FF, 88 carry.
    """
    i: In(stream.Signature(8, always_ready=True))
    o: Out(stream.Signature(ImuSample))
    good_frames: Out(16)
    bad_frames: Out(16)
    missing: Out(16)
    resyncs: Out(16)
    dropped: Out(16)

    def elaborate(self, platform):
        m = Module()
        counter_bits = (COUNTER_MODULO - 1).bit_length()
        w = [Signal(8, name=f"w{i}") for i in range(FRAME_LEN)]     # w[0] oldest
        fresh = Signal()            # the window gained a byte on the previous cycle

        m.d.sync += fresh.eq(self.i.valid)
        with m.If(self.i.valid):
            m.d.sync += [w[i].eq(w[i + 1]) for i in range(FRAME_LEN - 1)]
            m.d.sync += w[-1].eq(self.i.payload)

        counter = Cat(w[2], w[1])
        samples = [Cat(w[4 + 2 * i], w[3 + 2 * i]) for i in range(N_CHANNELS)]
        valid = Signal()
        m.d.comb += valid.eq((w[0] == FRAME_START) & (w[-1] == FRAME_END)
                             & _below_power_of_two(counter, COUNTER_MODULO)
                             & Cat(*[_below_power_of_two(s, SAMPLE_MAX + 1)
                                     for s in samples]).all())

        locked = Signal()
        phase = Signal(range(FRAME_LEN))
        reference = Signal(counter_bits)
        skipped = Signal(counter_bits)
        at_boundary = Signal()
        m.d.comb += [
            skipped.eq(counter[:counter_bits] - reference - 1),
            at_boundary.eq(locked & (phase == FRAME_LEN - 1)),
        ]

        out = HeldOutput(m, self.o)

        with m.If(fresh):
            with m.If(valid):
                saturating_increment(m, self.good_frames)
                m.d.sync += [locked.eq(1), phase.eq(0), reference.eq(counter[:counter_bits])]
                gap = Signal()
                with m.If(at_boundary):
                    saturating_add(m, self.missing, skipped)
                    m.d.comb += gap.eq(skipped != 0)
                with m.Else():
                    saturating_increment(m, self.resyncs)
                    m.d.comb += gap.eq(1)
                with m.If(out.free):
                    out.load(counter=counter, gap=gap, **dict(zip(CHANNELS, samples)))
                with m.Else():
                    saturating_increment(m, self.dropped)
            with m.Elif(at_boundary):
                saturating_increment(m, self.bad_frames)
                m.d.sync += locked.eq(0)
            with m.Elif(locked):
                m.d.sync += phase.eq(phase + 1)
        return m
