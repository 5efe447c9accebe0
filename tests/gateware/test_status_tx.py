# amaranth: UnusedElaboratable=no
"""StatusSerializer alone, the status merge's waiting, and the relay's telemetry (request byte,
period, counters) in the Amaranth simulator."""
import random

from amaranth.sim import Simulator

from gateware.layouts import RelayStatus
from gateware.status_tx import StatusSerializer
from protocol import NOMINAL_BAUD, encode_frame
from protocol.decode import StreamDecoder
from protocol.status import (STATUS_COUNTERS, STATUS_LEN, STATUS_MAX, STATUS_REQUEST,
                             RelayStatus as Status, decode_status, encode_status)
from sim.testbench import LineMonitor, drive_line, line_transitions
from tests.gateware.test_pc_merge import N, run as run_merge
from tests.gateware.test_relay import CPB, relay, run


def serialize(snapshots, ready_prob=1.0, seed=0):
    """Each snapshot set on `counters` while its frame waits, changed again once its 'S' is
    taken (the frame must keep the value of that moment)."""
    dut = StatusSerializer()
    out = bytearray()
    rng = random.Random(seed)

    async def source(ctx):
        for k, snap in enumerate(snapshots):
            ctx.set(dut.counters, snap)
            ctx.set(dut.request, 1)
            await ctx.tick()
            ctx.set(dut.request, 0)
            while len(out) <= k * STATUS_LEN:       # until the 'S' is out
                await ctx.tick()
            ctx.set(dut.counters, dict.fromkeys(STATUS_COUNTERS, 0x1234))
            while len(out) < (k + 1) * STATUS_LEN:
                await ctx.tick()

    async def sink(ctx):
        while len(out) < STATUS_LEN * len(snapshots):
            ctx.set(dut.o.ready, rng.random() < ready_prob)
            await ctx.tick()
        ctx.set(dut.o.ready, 0)

    async def monitor(ctx):
        async for _, _, valid, ready, data in ctx.tick().sample(dut.o.valid, dut.o.ready,
                                                                dut.o.payload):
            if valid and ready:
                out.append(data)

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(source)
    sim.add_testbench(sink)
    sim.add_process(monitor)
    sim.run_until(1e-6 * (STATUS_LEN * len(snapshots) / ready_prob * 3 + 100))
    return bytes(out)


def test_bytes_equal_protocol_encoding_with_sequence_and_saturation():
    rng = random.Random(3)
    snaps = [{n: rng.choice([0, 1, 0x5A41, STATUS_MAX, rng.randrange(STATUS_MAX)])
              for n in STATUS_COUNTERS} for _ in range(4)]
    snaps.append(dict.fromkeys(STATUS_COUNTERS, STATUS_MAX))
    got = serialize(snaps, ready_prob=0.6)
    want = b"".join(encode_status(Status(k, s)) for k, s in enumerate(snaps))
    assert got == want
    assert decode_status(got[-STATUS_LEN:]).saturated == list(STATUS_COUNTERS)
    assert RelayStatus.size == 16 * len(STATUS_COUNTERS)


def test_status_merge_waits_for_a_gap_instead_of_dropping():
    from gateware.pc_merge import FrameBoundaryMerge
    import tests.gateware.test_pc_merge as tpm
    orig = tpm.FrameBoundaryMerge
    tpm.FrameBoundaryMerge = lambda frame_len: FrameBoundaryMerge(frame_len, drop=False)
    try:
        ev = {0: ("imu", 1), 2: ("end",), 3: ("imu", 2), 30: ("att", [0xA0, 0xA1, 0xA2, 0xA3]),
              60: ("imu", 3), 63: ("end",), 90: ("imu", 4)}
        out, res = run_merge(ev)
    finally:
        tpm.FrameBoundaryMerge = orig
    assert N == 4 and out == [1, 2, 3, 0xA0, 0xA1, 0xA2, 0xA3, 4]
    assert res == dict(sent=1, dropped=0)


def test_relay_answers_request_between_frames_and_keeps_it_from_the_imu():
    """Two IMU frames back to back, a request byte and a config byte from the PC mid-frame:
    the status frame comes in the gap after the first IMU frame (offered there, it is held
    until the PC transmitter takes it while the second frame waits in the FIFO), counts it,
    and only the config byte reaches the IMU."""
    dut = relay(status=True, status_period_s=0)
    pc, imu = LineMonitor(dut.pc_tx), LineMonitor(dut.imu_tx)
    data = encode_frame(1, [0x53] * 6) + encode_frame(2, [512] * 6)

    async def pc_side(ctx):
        await drive_line(ctx, dut.pc_rx, line_transitions(bytes([STATUS_REQUEST, 0x13]), CPB,
                                                          start=40.3))

    async def main(ctx):
        ctx.set(dut.sw, 0)
        await drive_line(ctx, dut.imu_rx, line_transitions(data, CPB, start=10.5))
        await ctx.tick().repeat(int((STATUS_LEN + 4) * 10 * CPB))

    from sim.testbench import run_sim
    run_sim(dut, main, processes=[pc.process, imu.process], background=[pc_side])
    out = bytes(b for b, _ in pc.decode(CPB))
    dec = StreamDecoder()
    frames = dec.feed(out) + dec.finish()
    assert out[:16] + out[16 + STATUS_LEN:] == data and dec.stats.skipped_bytes == 0
    assert [type(f).__name__ for f in frames] == ["ImuFrame", "RelayStatus", "ImuFrame"]
    st = frames[1]
    assert st.seq == 0 and st.counters["framer_good"] == 1
    assert sum(st.counters.values()) - 1 == st.counters["framer_resyncs"] == 1   # the first lock
    assert [b for b, _ in imu.decode(CPB)] == [0x13]


def test_relay_sends_status_periodically_also_with_a_silent_imu():
    period = 0.01                                      # the shortest: 18 432 clocks here
    dut = relay(status=True, status_period_s=period)
    pc = LineMonitor(dut.pc_tx)

    async def main(ctx):
        await ctx.tick().repeat(int(2 * period * 16 * NOMINAL_BAUD + (STATUS_LEN + 2) * 10 * CPB))

    run(dut, main, pc)
    frames = StreamDecoder().feed(bytes(b for b, _ in pc.decode(CPB)))
    assert [f.seq for f in frames] == [0, 1]
    assert all(v == 0 for f in frames for v in f.counters.values())


def test_kalman_relay_with_status_chains_both_merges():
    """--kalman --status: the status merge takes the attitude merge's output (elaboration
    only here; the datapath's simulation is in test_relay_kalman)."""
    from amaranth.back import rtlil
    from gateware.config import RelayConfig
    from gateware.relay import IMURelay
    r = IMURelay(RelayConfig(kalman=True, status=True))
    text = rtlil.convert(r)
    assert "status_merge" in text and "pc_merge" in text and "status_tx" in text
    assert r.status_merge.drop is False and r.pc_merge.drop is True
