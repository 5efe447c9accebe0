"""cocotb testbench: the emitted KalmanDatapath Verilog against gateware.kalman_model.

Environment: KALMAN_RANDOM, KALMAN_MOTION (sample counts), KALMAN_SEED, KALMAN_PROGRAM (the
datapath program the Verilog was emitted with, default seed).
"""
import os

import cocotb
from amaranth import Shape
from cocotb.clock import Clock
from cocotb.triggers import ReadOnly, RisingEdge

from gateware.kalman_model import KalmanModel
from gateware.kalman_program import program_named
from gateware.layouts import AttitudeResult, CalibWrite, ImuSample
from protocol import CHANNELS
from protocol.calibration import REG

from tests.gateware.kalman_vectors import motion_counts, random_counts


def pack(layout, values):
    return layout.const(values).as_value().value


def unpack(layout, word):
    out = {}
    for name, field in layout:
        v = (word >> field.offset) & ((1 << field.width) - 1)
        if Shape.cast(field.shape).signed and v >> (field.width - 1):
            v -= 1 << field.width
        out[name] = v
    return out


async def run_vectors(dut, raw, rate_index, sens, writes=None, gaps=None):
    dut.rate.value = rate_index
    dut.sensitivity.value = sens
    dut.o__ready.value = 1
    dut.i__valid.value = 0
    dut.calib__valid.value = 0
    dut.rst.value = 1
    for _ in range(3):
        await RisingEdge(dut.clk)
    dut.rst.value = 0
    model = KalmanModel(rate_index, sens, program=program_named(os.environ.get("KALMAN_PROGRAM",
                                                                              "seed")))
    writes = writes or {}
    for n, row in enumerate(raw.tolist()):
        for addr, value in writes.get(n, ()):
            dut.calib__payload.value = pack(CalibWrite, {"addr": addr, "value": value})
            dut.calib__valid.value = 1
            while True:
                await RisingEdge(dut.clk)
                if dut.calib__ready.value:
                    break
            dut.calib__valid.value = 0
            model.write(addr, value)
        gap = bool(gaps is not None and gaps[n])
        dut.i__payload.value = pack(ImuSample, {"counter": n & 0x7FFF, "gap": gap,
                                                **dict(zip(CHANNELS, row))})
        dut.i__valid.value = 1
        while True:
            await RisingEdge(dut.clk)
            if dut.i__ready.value:
                break
        dut.i__valid.value = 0
        while True:
            await RisingEdge(dut.clk)
            await ReadOnly()
            if dut.o__valid.value:
                break
        got = unpack(AttitudeResult, int(dut.o__payload.value))
        want = model.step(n & 0x7FFF, row, gap)
        got = tuple(got[k] for k in ("counter", "pitch", "roll", "pitch_bias", "roll_bias",
                                     "status"))
        assert got == want, f"sample {n}: verilog {got} != model {want}"
        await RisingEdge(dut.clk)
    return n + 1


@cocotb.test()
async def random_and_motion(dut):
    cocotb.start_soon(Clock(dut.clk, 10, unit="ns").start())
    seed = int(os.environ.get("KALMAN_SEED", "1"))
    nr = int(os.environ.get("KALMAN_RANDOM", "2000"))
    nm = int(os.environ.get("KALMAN_MOTION", "3000"))
    import numpy as np
    raw = random_counts(nr, seed)
    gaps = np.random.default_rng(seed).random(nr) < 0.05
    writes = {nr // 3: [(REG["acc_offset_ay"], 0), (REG["acc_scale_ay"], 0xFFFF),
                        (REG["gyro_offset_roll"], 0), (REG["gyro_scale_roll"], 0xFFFF)],
              nr // 2: [(REG["acc_offset_ay"], 512 << 6), (REG["acc_scale_ay"], 0),
                        (REG["gyro_offset_roll"], 512 << 6), (REG["gyro_scale_roll"], 0)]}
    n1 = await run_vectors(dut, raw, 3, 0, writes=writes, gaps=gaps)
    n2 = await run_vectors(dut, motion_counts(nm, seed=seed), 1, 2)
    dut._log.info("bit-exact on %d random and %d motion samples", n1, n2)
