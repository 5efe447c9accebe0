# amaranth: UnusedElaboratable=no
"""Framer against clean and corrupted byte streams: exact counts, payloads, recovery."""
import random

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from gateware.framer import COUNTER_MAX, FramerModel
from protocol import COUNTER_MODULO, FRAME_END, FRAME_LEN, FRAME_START, encode_frame
from sim.framer_replay import run_framer

TRICKY = (FRAME_START, FRAME_END, 0x100 | FRAME_START, 0x200 | FRAME_END, 0x300 | FRAME_START,
          0x300 | FRAME_END, 0, 3, 0x3FF)


def model_of(data):
    model = FramerModel().feed(data)
    return [(c, s, g) for _, c, s, g in model.frames], model


# --- stream generation ----------------------------------------------------------------
@st.composite
def frame_runs(draw, max_frames=10):
    n = draw(st.integers(2, max_frames))
    counter = draw(st.one_of(st.integers(0, COUNTER_MODULO - 1),
                             st.integers(COUNTER_MODULO - 4, COUNTER_MODULO - 1),
                             st.sampled_from([FRAME_START << 8, FRAME_END << 8 | 0xFE,
                                              FRAME_START << 8 | FRAME_END - 1])))
    frames = []
    for _ in range(n):
        samples = draw(st.lists(st.one_of(st.integers(0, 1023), st.sampled_from(TRICKY)),
                                min_size=6, max_size=6))
        frames.append((counter, tuple(samples)))
        counter = (counter + 1 + draw(st.sampled_from([0] * 8 + [1, 2, 0x7000]))) % COUNTER_MODULO
    return frames


def byte_value():
    return st.one_of(st.integers(0, 255), st.sampled_from([FRAME_START, FRAME_END, 0, 3]))


@st.composite
def corruptions(draw, frames):
    """Apply random flips, drops, inserts, truncations and garbage runs.

    Returns the stream and, per byte, its index in the clean stream (None when the byte
    is inserted or altered)."""
    clean = b"".join(encode_frame(c, s) for c, s in frames)
    data, origin = list(clean), list(range(len(clean)))
    for _ in range(draw(st.integers(0, 4))):
        kind = draw(st.sampled_from(["flip", "drop", "insert", "truncate", "garbage"]))
        pos = draw(st.integers(0, max(len(data) - 1, 0)))
        if kind == "flip" and data:
            data[pos] ^= 1 << draw(st.integers(0, 7))
            origin[pos] = None
        elif kind == "drop" and data:
            del data[pos], origin[pos]
        elif kind == "insert":
            data.insert(pos, draw(byte_value()))
            origin.insert(pos, None)
        elif kind == "truncate":
            k = draw(st.integers(0, len(frames) - 1))
            cut = draw(st.one_of(st.just(2), st.integers(1, FRAME_LEN - 1)))
            end = FRAME_LEN * (k + 1)       # clean index just past frame k
            keep = [i for i, o in enumerate(origin) if o is None or not end - cut <= o < end]
            data, origin = [data[i] for i in keep], [origin[i] for i in keep]
        elif kind == "garbage":
            run = draw(st.lists(byte_value(), min_size=1, max_size=24))
            data[pos:pos] = run
            origin[pos:pos] = [None] * len(run)
    return bytes(data), origin


def intact_ends(origin, n_frames):
    """Stream index of the last byte of every clean frame that survives unbroken."""
    ends = {}
    for p in range(FRAME_LEN - 1, len(origin)):
        first = origin[p - FRAME_LEN + 1]
        if first is not None and first % FRAME_LEN == 0 and \
                origin[p - FRAME_LEN + 1:p + 1] == list(range(first, first + FRAME_LEN)):
            ends[p] = first // FRAME_LEN
    return ends


# --- properties -----------------------------------------------------------------------
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_corrupted_streams_match_model_and_recover_every_intact_frame(data):
    frames = data.draw(frame_runs())
    stream_, origin = data.draw(corruptions(frames))
    idle = data.draw(st.one_of(st.just(None), st.lists(st.integers(0, 3), min_size=len(stream_),
                                                         max_size=len(stream_))))
    outs, counts = run_framer(stream_, idle)
    expected, model = model_of(stream_)
    assert outs == expected
    assert counts == dict(model.counts(), dropped=0)

    # every frame that survived unbroken is recognised, with its exact payload
    ends = intact_ends(origin, len(frames))
    accepted = {end: (c, s) for end, c, s, _ in model.frames}
    for end, j in ends.items():
        assert accepted.get(end) == frames[j]
    # and a frame read from untouched bytes is always one of them (no misaligned match)
    for end, c, s, _ in model.frames:
        window = origin[end - FRAME_LEN + 1:end + 1]
        if None not in window and window == list(range(window[0], window[0] + FRAME_LEN)):
            assert end in ends and (c, s) == frames[ends[end]]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frame_runs(max_frames=14))
def test_clean_stream_exact_counts_without_model(frames):
    data = b"".join(encode_frame(c, s) for c, s in frames)
    outs, counts = run_framer(data)
    assert [(c, s) for c, s, _ in outs] == frames
    skips = [(b[0] - a[0] - 1) % COUNTER_MODULO for a, b in zip(frames, frames[1:])]
    assert [g for _, _, g in outs] == [True] + [k != 0 for k in skips]
    assert counts == dict(good_frames=len(frames), bad_frames=0,
                          missing=min(sum(skips), COUNTER_MAX), resyncs=1, dropped=0)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frame_runs(), st.lists(st.booleans(), min_size=1, max_size=40), st.data())
def test_slow_consumer_drops_are_counted_never_stall(frames, ready, data):
    stream_, _ = data.draw(corruptions(frames))
    outs, counts = run_framer(stream_, ready=[int(r) for r in ready] + [1])
    expected, model = model_of(stream_)
    it = iter(expected)
    assert all(o in it for o in outs)               # an in-order subsequence of the model's
    assert counts["dropped"] == len(expected) - len(outs)
    assert {k: counts[k] for k in model.counts()} == model.counts()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_false_candidates_never_hide_the_real_frame(data):
    """The only two ways a valid window can end inside an intact frame: 14 bytes shaped
    like a frame head before a frame whose counter high byte is 'Z', or a lone 'A' before
    a frame with counter and sample low bytes <= 3 and yaw low byte 'Z'."""
    head = b"".join(encode_frame(c, s) for c, s in data.draw(frame_runs(max_frames=3)))
    lo = st.integers(0, 3)
    if data.draw(st.booleans()):
        fake = data.draw(frame_runs(max_frames=2))[0]
        prefix = encode_frame(*fake)[:14]
        start = FRAME_END << 8 | data.draw(st.integers(0, 0xFC))
        samples = [data.draw(st.integers(0, 1023)) for _ in range(6)]
    else:
        prefix = bytes([FRAME_START])
        start = data.draw(st.integers(0, 0x7FFF)) & ~0xFC
        samples = [data.draw(st.integers(0, 3)) << 8 | data.draw(lo) for _ in range(5)]
        samples.append(data.draw(st.integers(0, 3)) << 8 | FRAME_END)
    real = [(start + i, tuple(samples)) for i in range(3)]
    stream_ = head + prefix + b"".join(encode_frame(c, s) for c, s in real)
    outs, counts = run_framer(stream_)
    expected, model = model_of(stream_)
    assert outs == expected and counts == dict(model.counts(), dropped=0)
    assert len(outs) == len(head) // FRAME_LEN + 1 + 3      # the false one and every real one
    assert [(c, s) for c, s, _ in outs[-3:]] == real
    assert outs[-3][2] and not outs[-2][2] and not outs[-1][2]


# --- hand-computed cases --------------------------------------------------------------
def frames_bytes(counters, samples=(0x041, 0x05A, 0x341, 0x35A, 0x3FF, 0)):
    return [encode_frame(c, samples) for c in counters]


def test_truncated_frame_counts_one_bad_and_resyncs():
    f = frames_bytes([0x7FFE, 0x7FFF, 0, 1, 2, 3])
    data = b"xxAZ" + f[0] + f[1] + f[2][:9] + f[3] + f[4] + f[5]
    outs, counts = run_framer(data)
    assert [(c, g) for c, _, g in outs] == [(0x7FFE, True), (0x7FFF, False), (1, True),
                                            (2, False), (3, False)]
    assert counts == dict(good_frames=5, bad_frames=1, missing=0, resyncs=2, dropped=0)


def test_gap_and_missing_across_wrap():
    data = b"".join(frames_bytes([0x7FFD, 0x7FFE, 2, 3, 0x10]))
    outs, counts = run_framer(data)
    assert [g for _, _, g in outs] == [True, False, True, False, True]
    assert counts["missing"] == 3 + 12 and counts["bad_frames"] == 0


def test_missing_saturates():
    data = b"".join(frames_bytes([0, 0x7FFF, 0x7FFE, 0x7FFD]))
    _, counts = run_framer(data)
    assert counts["missing"] == COUNTER_MAX
    assert FramerModel().feed(data).missing == COUNTER_MAX


@pytest.mark.parametrize("bit", [0, 8, 14])
def test_missing_counts_a_damaged_counter_as_one_wrap(bit):
    """docs/protocol.md, framer_missing: a frame accepted in lock whose counter a bit flip
    changed (the frame stays valid: the stock frame has no check) makes two counter jumps, to
    the wrong value and back, whose gaps add up to exactly COUNTER_MODULO, whichever of bits
    0..14 flipped; so two such frames saturate the 16-bit counter (the soak's "odd"
    saturation). A real loss counts the frames lost. The host decoder counts the same."""
    from protocol.decode import decode_bytes
    counters = list(range(100, 110))
    frames = frames_bytes(counters)
    damaged = bytearray(frames[5])
    damaged[1 + (bit < 8)] ^= 1 << (bit % 8)          # counter high byte is [1], low [2]
    data = b"".join(frames[:5]) + bytes(damaged) + b"".join(frames[6:])
    outs, counts = run_framer(data)
    assert [g for _, _, g in outs] == [True] + [False] * 4 + [True, True] + [False] * 3
    assert counts == dict(good_frames=10, bad_frames=0, missing=COUNTER_MODULO, resyncs=1,
                          dropped=0)
    assert FramerModel().feed(data).missing == COUNTER_MODULO
    assert decode_bytes(data).stats.missing == COUNTER_MODULO
    # a second one saturates the framer's counter; the host's keeps counting
    twice = bytearray(data)
    twice[16 * 8 + 2] ^= 1
    assert run_framer(bytes(twice))[1]["missing"] == COUNTER_MAX
    assert decode_bytes(bytes(twice)).stats.missing == 2 * COUNTER_MODULO
    # frames really lost (3 of them), in lock: exactly those
    lost = b"".join(frames[:4] + frames[7:])
    assert run_framer(lost)[1]["missing"] == 3 == decode_bytes(lost).stats.missing


def test_false_candidate_does_not_hide_real_frame():
    # 14 bytes of a frame (lost yaw low byte and 'Z'), then a frame whose counter high byte
    # is 'Z': the window ending there is valid but false; the real frame is still found.
    f = frames_bytes([0x5A10, 0x5A11, 0x5A12], samples=(1, 2, 3, 4, 5, 6))
    data = f[0][:14] + f[1] + f[2]
    outs, counts = run_framer(data)
    assert outs[0] == (0x5A10, (1, 2, 3, 4, 5, FRAME_START), True)
    assert [(c, g) for c, _, g in outs[1:]] == [(0x5A11, True), (0x5A12, False)]
    assert counts == dict(good_frames=3, bad_frames=0, missing=0, resyncs=2, dropped=0)


def test_invalid_fields_reject_window():
    good = encode_frame(5, (1, 2, 3, 4, 5, 6))
    for pos, value in ((0, 0x42), (15, 0x5B), (1, 0x80), (3, 0x04), (13, 0xFF)):
        bad = bytearray(good)
        bad[pos] = value
        outs, counts = run_framer(bytes(bad))
        assert outs == [] and counts["good_frames"] == 0, pos


def test_back_to_back_outputs_with_consumer_stalled():
    data = b"".join(frames_bytes([1, 2, 3]))
    outs, counts = run_framer(data, ready=[0] * 100 + [1])
    assert [c for c, _, _ in outs] == [1]
    assert counts["dropped"] == 2 and counts["good_frames"] == 3


def test_model_random_garbage_is_rarely_a_frame():
    rng = random.Random(1)
    model = FramerModel().feed(bytes(rng.randrange(256) for _ in range(200_000)))
    assert model.good_frames == 0 and model.bad_frames == 0
