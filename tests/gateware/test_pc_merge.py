"""FrameBoundaryMerge alone: IMU bytes first, attitude frames only whole and in a gap."""
import random

import pytest
from amaranth.sim import Simulator

from gateware.pc_merge import FrameBoundaryMerge

N = 4          # a short attitude "frame" keeps the cases readable


def run(events, cycles=200, seed=0):
    """events: {cycle: ("imu", byte) | ("end",) | ("att", bytes)}; the sink takes a byte
    every third cycle. Returns the bytes out and the counters; checks the stream rules on
    `o` on every cycle (an offered byte stays, unchanged, until taken)."""
    dut = FrameBoundaryMerge(frame_len=N)
    out, imu_q, att_q = [], [], []
    res = {}

    async def tb(ctx):
        waiting = None
        for cyc in range(cycles):
            ev = events.get(cyc, ())
            ctx.set(dut.frame_end, 1 if ev and ev[0] == "end" else 0)
            ctx.set(dut.imu_byte, 1 if ev and ev[0] == "imu" else 0)
            if ev and ev[0] == "imu":
                imu_q.append(ev[1])
            if ev and ev[0] == "att":
                att_q.extend(ev[1])
            ctx.set(dut.imu.valid, bool(imu_q))
            ctx.set(dut.imu.payload, imu_q[0] if imu_q else 0)
            ctx.set(dut.att.valid, bool(att_q))
            ctx.set(dut.att.payload, att_q[0] if att_q else 0)
            ctx.set(dut.o.ready, cyc % 3 == 0)
            if waiting is not None:
                assert (ctx.get(dut.o.valid), ctx.get(dut.o.payload)) == (1, waiting), cyc
            offered = ctx.get(dut.o.valid) and not ctx.get(dut.o.ready)
            waiting = ctx.get(dut.o.payload) if offered else None
            if ctx.get(dut.o.valid) and ctx.get(dut.o.ready):
                out.append(ctx.get(dut.o.payload))
            if ctx.get(dut.imu.ready) and imu_q:
                imu_q.pop(0)
            if ctx.get(dut.att.ready) and att_q:
                att_q.pop(0)
            await ctx.tick()
        res.update(sent=ctx.get(dut.att_sent), dropped=ctx.get(dut.att_dropped))

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(tb)
    sim.run()
    return out, res


def test_attitude_frame_goes_out_whole_in_a_gap():
    ev = {0: ("imu", 1), 4: ("imu", 2), 6: ("end",), 10: ("att", [0xA0, 0xA1, 0xA2, 0xA3]),
          14: ("imu", 3)}            # an IMU byte arriving mid attitude frame waits
    out, res = run(ev)
    assert out == [1, 2, 0xA0, 0xA1, 0xA2, 0xA3, 3]
    assert res == dict(sent=1, dropped=0)


def test_offered_attitude_byte_is_held_when_an_imu_byte_arrives():
    """docs/formal.md, finding 1: the first attitude byte is offered in a gap at cycle 7
    while the sink is not ready (it takes on cycles divisible by 3); an IMU byte arrives at
    cycle 8. The offer stays, the frame goes out whole, then the IMU byte."""
    ev = {0: ("imu", 1), 3: ("end",), 7: ("att", [0xA0, 0xA1, 0xA2, 0xA3]), 8: ("imu", 2)}
    out, res = run(ev, cycles=60)
    assert out == [1, 0xA0, 0xA1, 0xA2, 0xA3, 2]
    assert res == dict(sent=1, dropped=0)


def test_attitude_frame_without_a_gap_is_dropped_not_interleaved():
    ev = {0: ("imu", 1), 2: ("end",), 3: ("imu", 2), 30: ("att", [0xA0, 0xA1, 0xA2, 0xA3]),
          60: ("imu", 3)}
    out, res = run(ev)
    assert out == [1, 2, 3]
    assert res == dict(sent=0, dropped=1)


@pytest.mark.parametrize("seed", range(5))
def test_random_traffic_keeps_imu_order_and_whole_frames(seed):
    rng = random.Random(seed)
    ev, imu, t = {}, [], 0
    while t < 900:
        t += rng.randrange(1, 12)
        kind = rng.choice(["imu", "imu", "end", "att"])
        if kind == "imu":
            imu.append(len(imu) & 0x7F)
            ev[t] = ("imu", imu[-1])
        elif kind == "end":
            ev[t] = ("end",)
        else:
            ev[t] = ("att", [0x80 | k for k in range(N)])
    out, res = run(ev, cycles=1500)
    assert [b for b in out if b < 0x80] == imu          # every IMU byte, in order
    att = [i for i, b in enumerate(out) if b >= 0x80]
    assert len(att) == N * res["sent"]
    for k in range(0, len(att), N):                    # attitude frames contiguous, whole
        assert att[k:k + N] == list(range(att[k], att[k] + N))
        assert [out[i] for i in att[k:k + N]] == [0x80 | j for j in range(N)]
