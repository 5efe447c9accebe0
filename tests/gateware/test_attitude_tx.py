"""AttitudeSerializer: the bytes it sends are protocol.attitude's encoding, CRC included, and
a consumer at least REFILL_CLOCKS + 1 clocks per byte (every UART here) sees each frame back
to back (o.valid high from the 'K' to the 'Z': the status merge relies on it)."""
import random

from amaranth.sim import Simulator

from gateware.attitude_tx import REFILL_CLOCKS, AttitudeSerializer
from protocol.attitude import ATT_LEN, Attitude, decode_attitude, encode_attitude

FIELDS = ("counter", "pitch", "roll", "pitch_bias", "roll_bias", "status")


def serialize(results, ready_prob=1.0, seed=0, pace=None):
    """The bytes out for `results`, and the clocks inside a frame (after its 'K' was offered,
    before its 'Z' was taken) with o.valid low. `pace`: the consumer takes a byte offered
    exactly every `pace` clocks (a UART), else it is ready with probability `ready_prob`."""
    dut = AttitudeSerializer()
    out = bytearray()
    rng = random.Random(seed)
    gaps = [0]

    async def source(ctx):
        for r in results:
            ctx.set(dut.i.valid, 1)
            ctx.set(dut.i.payload, dict(zip(FIELDS, r)))
            await ctx.tick().until(dut.i.ready)
            ctx.set(dut.i.valid, 0)

    async def sink(ctx):
        t = 0
        while len(out) < ATT_LEN * len(results):
            ready = (t % pace == 0) if pace else rng.random() < ready_prob
            ctx.set(dut.o.ready, ready)
            await ctx.tick()
            t += 1
        ctx.set(dut.o.ready, 0)

    async def monitor(ctx):
        async for clk_edge, rst, valid, ready, data in ctx.tick().sample(
                dut.o.valid, dut.o.ready, dut.o.payload):
            in_frame = len(out) % ATT_LEN != 0
            if in_frame and not valid:
                gaps[0] += 1
            if valid and ready:
                out.append(data)

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(source)
    sim.add_testbench(sink)
    sim.add_process(monitor)
    per_byte = max(pace or 1 / ready_prob, REFILL_CLOCKS + 1)
    sim.run_until(1e-6 * (ATT_LEN * len(results) * per_byte * 3 + 100))
    return bytes(out), gaps[0]


def random_results(n, seed):
    rng = random.Random(seed)
    return [(rng.randrange(0x8000), rng.randrange(-32768, 32768), rng.randrange(-32768, 32768),
             rng.randrange(-32768, 32768), rng.randrange(-32768, 32768), rng.randrange(256))
            for _ in range(n)]


def encoded(res):
    return b"".join(encode_attitude(Attitude(*r)) for r in res)


def test_bytes_equal_protocol_encoding():
    res = random_results(20, 1) + [(0x7FFF, -32768, 32767, -1, 0, 0xFF), (0, 0, 0, 0, 0, 0)]
    got, _ = serialize(res)
    assert got == encoded(res)
    for k in range(len(res)):
        assert decode_attitude(got[k * ATT_LEN:(k + 1) * ATT_LEN]) == Attitude(*res[k])


def test_backpressure_keeps_every_byte():
    res = random_results(6, 2)
    got, _ = serialize(res, ready_prob=0.3, seed=4)
    assert got == encoded(res)


def test_back_to_back_at_a_uart_pace():
    res = random_results(3, 3)
    got, gaps = serialize(res, pace=REFILL_CLOCKS + 1)
    assert got == encoded(res) and gaps == 0


def test_a_faster_consumer_waits_inside_a_frame():
    """The pace bound is tight: one clock faster and o.valid drops inside a frame (the bytes
    are still the frame's)."""
    res = random_results(2, 4)
    got, gaps = serialize(res, pace=REFILL_CLOCKS)
    assert got == encoded(res) and gaps > 0
