# amaranth: UnusedElaboratable=no
"""KalmanDatapath against the bit-exact model, in the Amaranth simulator."""
import numpy as np
import pytest
from amaranth.sim import Simulator

from gateware.kalman import KalmanDatapath
from gateware.kalman_model import KalmanModel, STATUS_CALIB
from protocol import CHANNELS, RATES_HZ
from protocol.attitude import (STATUS_GAP, STATUS_PITCH_DEGENERATE, STATUS_ROLL_DEGENERATE,
                               STATUS_SATURATED)
from protocol.calibration import REG

from .kalman_vectors import motion_counts, random_counts
from .stream_helpers import feed_datapath


def run_dut(raw, rate_index=3, sensitivity_index=0, writes=None, gaps=None):
    """Feed the rows of raw; `writes` maps a row index to [(addr, value)] written before it.
    Returns (results, latencies in cycles from the input transfer to the output valid)."""
    return feed_datapath(KalmanDatapath(), raw, rates=rate_index, sens=sensitivity_index,
                         writes=writes, gaps=gaps)


def run_model(raw, rate_index=3, sensitivity_index=0, writes=None, gaps=None):
    model = KalmanModel(rate_index, sensitivity_index)
    out = []
    for n, row in enumerate(raw.tolist()):
        for addr, value in (writes or {}).get(n, ()):
            model.write(addr, value)
        out.append(model.step(n & 0x7FFF, row, bool(gaps and gaps[n])))
    return out


def assert_same(hw, sw):
    assert len(hw) == len(sw)
    for n, (h, s) in enumerate(zip(hw, sw)):
        assert h == s, f"sample {n}: gateware {h} != model {s}"


@pytest.mark.parametrize("rate_index,sens", [(3, 0), (0, 3)])
def test_random_bit_exact(rate_index, sens):
    raw = random_counts(150, seed=10 + rate_index)
    gaps = list(np.random.default_rng(5).random(len(raw)) < 0.1)
    # extreme calibration for a while: accelerations and the integrated angle saturate
    writes = {50: [(REG["acc_offset_ax"], 0), (REG["acc_scale_ax"], 0xFFFF),
                   (REG["gyro_offset_pitch"], 0), (REG["gyro_scale_pitch"], 0xFFFF)],
              110: [(REG["acc_offset_ax"], 512 << 6), (REG["acc_scale_ax"], 0),
                    (REG["gyro_offset_pitch"], 512 << 6), (REG["gyro_scale_pitch"], 0)]}
    hw, lat = run_dut(raw, rate_index, sens, writes=writes, gaps=gaps)
    sw = run_model(raw, rate_index, sens, writes=writes, gaps=gaps)
    assert_same(hw, sw)
    flags = np.bitwise_or.reduce([r[5] for r in sw])
    # the vectors do exercise degenerate input, gaps and saturation
    assert flags & STATUS_PITCH_DEGENERATE and flags & STATUS_ROLL_DEGENERATE
    assert flags & STATUS_GAP and flags & STATUS_SATURATED


def test_motion_bit_exact_and_latency():
    raw = motion_counts(600)
    hw, lat = run_dut(raw)
    assert_same(hw, run_model(raw))
    assert max(lat) == min(lat) <= 200


def test_calibration_writes_bit_exact():
    raw = motion_counts(120, seed=3)
    writes = {0: [(REG["acc_offset_ax"], 500 << 6), (REG["gyro_scale_roll"], 40000)],
              40: [(REG["acc_scale_az"], 9000), (REG["gyro_offset_pitch"], (530 << 6) + 17)],
              80: [(REG["acc_min"], 0xFFFF)]}    # every sample degenerate from here on
    hw, _ = run_dut(raw, 2, 1, writes=writes)
    sw = run_model(raw, 2, 1, writes=writes)
    assert_same(hw, sw)
    assert sw[0][5] & STATUS_CALIB and sw[40][5] & STATUS_CALIB and not sw[1][5] & STATUS_CALIB
    assert all(r[5] & STATUS_PITCH_DEGENERATE for r in sw[80:])


def test_degenerate_is_flagged_and_finite():
    raw = np.full((20, 6), 512)        # all accelerations zero, gyros at their zero rate
    sw = run_model(raw)
    assert all(r[5] & (STATUS_PITCH_DEGENERATE | STATUS_ROLL_DEGENERATE) ==
               STATUS_PITCH_DEGENERATE | STATUS_ROLL_DEGENERATE for r in sw)
    assert all(r[1] == 0 and r[2] == 0 for r in sw)   # prediction only, from rest
    hw, _ = run_dut(raw[:5])
    assert_same(hw, sw[:5])


def test_rates_table():
    assert len(RATES_HZ) == 4
    with pytest.raises(ValueError):
        KalmanDatapath(cordic_iterations=5)


def run_schedule(raw, counters, rates, sens=0):
    """Gateware and model with the rate index `rates[n]` and counter `counters[n]` in force
    for sample n (a configuration change between two samples, dropped frames)."""
    hw, _ = feed_datapath(KalmanDatapath(), raw, rates=list(rates), counters=counters,
                          sens=sens)
    model = KalmanModel(rates[0], sens)
    sw = []
    for n, row in enumerate(raw.tolist()):
        model.rate_index = rates[n]
        sw.append(model.step(counters[n], row))
    return hw, sw


def test_dt_follows_rate_change_and_counter_gaps_bit_exact():
    # counters skip (dropped frames: 1, 5, 300 and a wrap-around), the rate changes between
    # two samples; the step is taken modulo 2**15 and limited to STEP_MAX
    counters = list(range(0, 30)) + list(range(31, 50)) + list(range(55, 60)) \
        + list(range(360, 372)) + [(32760 + k) % 32768 for k in range(15)]
    rates = [3] * 40 + [0] * 25 + [2] * 16
    raw = motion_counts(len(counters), seed=4)
    hw, sw = run_schedule(raw, counters, rates)
    assert_same(hw, sw)
    # the first sample at a new rate already integrates with that rate's dt
    from gateware.kalman_model import counter_step
    assert counter_step(31, 29) == 2 and counter_step(360, 59) == 255
    assert counter_step(2, 32760) == 10 and counter_step(5, None) == 1


@pytest.mark.parametrize("degenerate", [False, True])
def test_sample_cycles_match_the_compiled_schedule(degenerate):
    """The clocks from accepting a sample to idle (result taken at once) are the compiler's
    static walk of the schedule, which the relay's fit check uses as its bound."""
    raw = np.full((3, 6), 512) if degenerate else motion_counts(3, seed=5)
    dut = KalmanDatapath()
    busy = []

    async def tb(ctx):
        ctx.set(dut.o.ready, 1)
        for n, row in enumerate(raw.tolist()):
            ctx.set(dut.i.valid, 1)
            ctx.set(dut.i.payload, {"counter": n, "gap": False, **dict(zip(CHANNELS, row))})
            await ctx.tick().until(dut.i.ready)
            ctx.set(dut.i.valid, 0)
            cycles = 0
            while not ctx.get(dut.i.ready):
                await ctx.tick()
                cycles += 1
            busy.append(cycles)

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(tb)
    sim.run()
    assert busy == [dut.compiled.sample_cycles(degenerate)] * len(raw)
    assert max(busy) <= dut.compiled.worst_sample_cycles() <= 200


def test_divider_magnitude_and_sign_match_the_model():
    """SerialDivider alone: |quotient| and its sign (applied by the MAC) equal the model's
    divide, saturation and both signs included, in frac + 2 clocks after the start edge.
    Denominators <= 0 saturate too: a corrupted sample accepted by the framer (the stock
    frame has no check) can drive the covariance negative (found in a --kalman --faults
    board run)."""
    import random
    from gateware.divider import SerialDivider
    from gateware.kalman_model import divide
    from gateware.kalman_program import DIV_FRAC, MUL_W
    dut = SerialDivider(DIV_FRAC, MUL_W)
    rng, lim = random.Random(1), 1 << (MUL_W - 1)
    cases = [(-5, 7), (5, 7), (-(1 << 33), 1 << 33), (0, 5), (7, 5), (-7, 5), (-(1 << 34), 3),
             ((1 << 34) - 1, 1 << 33), (-1, (1 << 34) - 1)]
    cases += [(rng.randrange(-lim, lim), rng.randrange(1, lim)) for _ in range(30)]
    cases += [(-1331164328, -1331164328), (17179869183, -4065336880), (5, 0), (-5, 0), (0, -1),
              (0, 0), (-lim, -1), (lim - 1, -lim), (-368418918, 1001990369)]
    cases += [(rng.randrange(-lim, lim), rng.randrange(-lim, lim)) for _ in range(20)]
    out = []

    async def tb(ctx):
        for n, d in cases:
            ctx.set(dut.start, 1)
            ctx.set(dut.num, n)
            ctx.set(dut.den, d)
            await ctx.tick()
            ctx.set(dut.start, 0)
            k = 0
            while not ctx.get(dut.done):
                await ctx.tick()
                k += 1
            q = ctx.get(dut.quotient)
            out.append((-q if ctx.get(dut.negative) else q, k))

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(tb)
    sim.run()
    assert [q for q, _ in out] == [divide(n, d, DIV_FRAC) for n, d in cases]
    assert {k for _, k in out} == {DIV_FRAC + 2}
