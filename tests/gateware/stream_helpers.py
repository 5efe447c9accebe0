"""Stream transactions for Amaranth testbenches of one-in, one-out components."""

__all__ = ["transact", "feed_datapath"]


async def transact(ctx, dut, payload):
    """Offer `payload` on `dut.i` until taken, then wait for `dut.o.valid`.

    Returns the output payload and the clocks from the accepting edge to a valid output.
    """
    ctx.set(dut.i.valid, 1)
    ctx.set(dut.i.payload, payload)
    await ctx.tick().until(dut.i.ready)
    ctx.set(dut.i.valid, 0)
    cycles = 0
    while not ctx.get(dut.o.valid):
        await ctx.tick()
        cycles += 1
    return ctx.get(dut.o.payload), cycles


def feed_datapath(dut, raw, *, rates=3, counters=None, sens=0, writes=None, gaps=None,
                  busy=False):
    """Run the rows of `raw` through a KalmanDatapath on the Amaranth simulator.

    rates       one rate index, or one per row (set before that row's transfer)
    counters    the counter of each row (default: the row number, modulo 2**15)
    writes      {row: [(addr, value)]}: calibration writes before that row
    gaps        per row, the transfer's gap flag
    busy        also wait, after each result, until the datapath is ready again
    Returns (results, per row the clocks to the result, or with `busy` the pair
    (clocks to the result, clocks until ready)). Results are (counter, pitch, roll,
    pitch_bias, roll_bias, status) tuples, as KalmanModel.step gives."""
    from amaranth.sim import Simulator

    from protocol import CHANNELS
    rows = raw.tolist()
    rates = rates if isinstance(rates, (list, tuple)) else [rates] * len(rows)
    results, lat = [], []

    async def tb(ctx):
        ctx.set(dut.sensitivity, sens)
        ctx.set(dut.o.ready, 1)
        for n, row in enumerate(rows):
            ctx.set(dut.rate, rates[n])
            for addr, value in (writes or {}).get(n, ()):
                ctx.set(dut.calib.valid, 1)
                ctx.set(dut.calib.payload, {"addr": addr, "value": value})
                await ctx.tick().until(dut.calib.ready)
                ctx.set(dut.calib.valid, 0)
            counter = counters[n] if counters is not None else n & 0x7FFF
            p, cycles = await transact(ctx, dut, {"counter": counter,
                                                  "gap": bool(gaps is not None and gaps[n]),
                                                  **dict(zip(CHANNELS, row))})
            results.append((p.counter, p.pitch, p.roll, p.pitch_bias, p.roll_bias, p.status))
            if busy:
                clocks = cycles
                while not ctx.get(dut.i.ready):
                    await ctx.tick()
                    clocks += 1
                lat.append((cycles, clocks))
            else:
                lat.append(cycles)
                await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(tb)
    sim.run()
    return results, lat
