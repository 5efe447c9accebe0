# amaranth: UnusedElaboratable=no
"""CordicVectoring against the model's cordic_vector (bit for bit) and against atan2/hypot."""
import math
import random

import pytest
from amaranth.sim import Simulator

from gateware.cordic import CordicVectoring, atan_table, cordic_gain
from gateware.kalman_model import (ATAN_TABLE, CORDIC_GAIN, CORDIC_ITERATIONS,
                                   CORDIC_WIDTH, cordic_vector)

from .stream_helpers import transact


def run(vectors, **kw):
    dut = CordicVectoring(**kw)
    out = []

    async def tb(ctx):
        ctx.set(dut.o.ready, 1)
        for x, y in vectors:
            p, cycles = await transact(ctx, dut, {"x": x, "y": y})
            out.append((p.magnitude, p.angle, cycles))
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(tb)
    sim.run()
    return out


def test_tables_match_model():
    assert atan_table(CORDIC_ITERATIONS, 32) == ATAN_TABLE
    assert cordic_gain(CORDIC_ITERATIONS) == CORDIC_GAIN


def test_bit_exact_and_accurate():
    rng = random.Random(1)
    lim = (1 << (CORDIC_WIDTH - 1)) - 1
    vec = [(rng.randrange(0, lim), rng.randrange(-lim, lim)) for _ in range(150)]
    vec += [(0, 0), (lim, lim), (lim, -lim), (0, lim), (0, -lim), (1, 0), (lim, 0),
            (-lim, 7), (-(lim + 1), -lim), (-1, -1),
            (rng.randrange(1 << 20), rng.randrange(-(1 << 20), 1 << 20))]
    got = run(vec)
    for (x, y), (mag, ang, cycles) in zip(vec, got):
        assert (mag, ang) == cordic_vector(x, y), (x, y)
        assert cycles == CORDIC_ITERATIONS
        if math.hypot(x, y) >= 1 << 16:     # angle resolution is relative to the LSB
            assert abs(ang / 2 ** 32 * 360 - math.degrees(math.atan2(y, abs(x)))) < 2e-4
            assert abs(mag - CORDIC_GAIN * math.hypot(x, y)) <= 2 + 1e-6 * math.hypot(x, y)


@pytest.mark.parametrize("kw", [dict(width=1), dict(iterations=0), dict(guard=True),
                                dict(width=8, guard=1, iterations=12), dict(angle_bits="32")])
def test_bad_parameters(kw):
    with pytest.raises(ValueError):
        CordicVectoring(**kw)


def test_small_instance():
    out = run([(100, 50), (100, -50)], width=12, iterations=10, guard=2, angle_bits=16)
    tab = atan_table(10, 16)
    for (x, y), (mag, ang, _) in zip([(100, 50), (100, -50)], out):
        assert (mag, ang) == cordic_vector(x, y, 10, 2, tab)


def run_pair(dut, pairs, gap=0, hold=0):
    """Each pass: vector 0, `gap` idle clocks, vector 1; the result is taken `hold` clocks
    after it is valid. Returns (magnitude0, angle0), (magnitude1, angle1), clocks, raws."""
    out = []

    async def tb(ctx):
        for (x0, y0), (x1, y1) in pairs:
            ctx.set(dut.i.valid, 1)
            ctx.set(dut.i.payload, {"x": x0, "y": y0})
            await ctx.tick().until(dut.i.ready)
            ctx.set(dut.i.valid, 0)
            for _ in range(gap):
                await ctx.tick()
            first, cycles = await transact(ctx, dut, {"x": x1, "y": y1})
            for _ in range(hold):
                await ctx.tick()
                assert ctx.get(dut.o.valid) and not ctx.get(dut.i.ready)
            p = ctx.get(dut.o.payload)
            assert p == first, "the result changed while it waited to be taken"
            ctx.set(dut.o.ready, 1)
            await ctx.tick()
            ctx.set(dut.o.ready, 0)
            out.append(((p.magnitude0, p.angle0), (p.magnitude1, p.angle1), cycles,
                        (p.raw0, p.raw1)))

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(tb)
    sim.run()
    return out


def test_pair_bit_exact_two_vectors_at_once():
    from gateware.cordic import CordicVectoringPair
    rng = random.Random(2)
    lim = (1 << (CORDIC_WIDTH - 1)) - 1
    pairs = [((rng.randrange(0, lim), rng.randrange(-lim, lim)),
              (rng.randrange(0, lim), rng.randrange(-lim, lim))) for _ in range(40)]
    pairs += [((0, 0), (lim, -lim)), ((lim, lim), (1, 0)), ((-lim, 5), (-(lim + 1), -lim)),
              ((-3, -(lim + 1)), (rng.randrange(-lim, 0), rng.randrange(-lim, lim)))]
    got = run_pair(CordicVectoringPair(), pairs)
    for (v0, v1), (r0, r1, cycles, (raw0, raw1)) in zip(pairs, got):
        assert r0 == cordic_vector(*v0) and r1 == cordic_vector(*v1), (v0, v1)
        assert cycles == CordicVectoringPair.latency(CORDIC_ITERATIONS)
        # the datapath reads raw and rounds it by the guard bits
        assert (raw0 + 4) >> 3 == r0[0] and (raw1 + 4) >> 3 == r1[0]


@pytest.mark.parametrize("kw", [dict(width=12, iterations=10, guard=2, angle_bits=16),  # masked
                                dict(width=12, iterations=8, guard=2, angle_bits=16),   # not
                                dict(width=30, iterations=30, guard=3, angle_bits=32),  # 5 levels
                                dict(width=8, iterations=1, guard=1, angle_bits=8)])
def test_pair_other_parameters_gaps_and_held_results(kw):
    from gateware.cordic import CordicVectoringPair
    rng = random.Random(3)
    lim = (1 << (kw["width"] - 1)) - 1
    pairs = [((rng.randrange(-lim, lim), rng.randrange(-lim, lim)),
              (rng.randrange(-lim, lim), rng.randrange(-lim, lim))) for _ in range(6)]
    pairs.append(((lim, -lim), (0, lim)))
    dut = CordicVectoringPair(**kw)
    tab = atan_table(kw["iterations"], kw["angle_bits"])
    for gap, hold in ((0, 0), (3, 2)):
        for (v0, v1), (r0, r1, cycles, _) in zip(pairs, run_pair(dut, pairs, gap, hold)):
            for v, r in ((v0, r0), (v1, r1)):
                assert r == cordic_vector(*v, kw["iterations"], kw["guard"], tab), (kw, v)
            assert cycles == CordicVectoringPair.latency(kw["iterations"])
