"""gateware.kalman_compiler alone: allocation, hazards of the schedule, refused programs."""
import pytest

from gateware import kalman_program as kp
from gateware.kalman_compiler import (ADDR_W, C_STAGE, CAL_BASE, CTRL, DST, WRITE_STAGE,
                                      compile_program, lower)
from protocol.calibration import N_REGISTERS

ONE, ZERO = kp.Const(1), kp.Const(0)


def test_seed_allocation_and_constants():
    c = compile_program(kp.SEED)
    assert all(c.addr[("cal", a)] == CAL_BASE + a for a in range(N_REGISTERS))
    addrs = list(c.addr.values())
    assert len(set(addrs)) == len(addrs) and max(addrs) < 1 << ADDR_W
    for key, a in c.addr.items():
        if key[0] == "const":
            assert c.init[a] == key[1]
        elif key[0] == "rate":
            assert a % 4 == 0 and tuple(c.init[a:a + 4]) == key[1]
    assert c.code[c.idle_pc]["ctrl"] == CTRL["idle"]
    assert c.code[-1] == {"ctrl": CTRL["jump"], "target": c.idle_pc}


def test_schedule_reads_only_written_values():
    """Replay the straight-line schedule: every register-file read (A/B at issue, C at
    issue + 3, CORDIC and divider inputs at their slot) comes after the last write of that
    address (issue + 5) that precedes it in the program."""
    c = compile_program(kp.SEED)
    written = {}                # address -> clock of its pending write
    for t, f in enumerate(c.code):
        reads = []
        if f.get("issue") or f.get("cin") or f.get("dstart"):
            if f.get("issue") is None or f.get("a_kind", 0) in (0, 1):
                reads.append((f.get("a_addr", 0), t))
            reads.append((f.get("b_addr", 0), t))
        if f.get("issue"):
            reads.append((f.get("c_addr", 0), t + C_STAGE))
        for a, when in reads:
            if a in written:
                assert when > written[a], f"clock {t}: address {a} read at {when}, written at {written[a]}"
        if f.get("issue") and f.get("dst") == DST["mem"]:
            written[f["dst_addr"]] = t + WRITE_STAGE
    issue = [t for t, f in enumerate(c.code) if f.get("issue")]
    assert len(issue) == sum(1 for _ in _macs(kp.SEED.reset + kp.SEED.sample))


def _macs(ops):
    for op in ops:
        if isinstance(op, kp.UnlessDegen):
            yield from _macs(op.ops)
        elif isinstance(op, kp.Mac):
            yield op


@pytest.mark.parametrize("sample, match", [
    ((kp.Mac(kp.Reg("x"), kp.CordicOut(0, "mag"), ONE, ZERO, 0, 35),), "before CordicWait"),
    ((kp.CordicWait(),), "without CordicStart"),
    ((kp.CordicStart(kp.Reg("a"), kp.Reg("b"), kp.Reg("c"), kp.Reg("d")),), "CORDIC running"),
    ((kp.CordicStart(kp.Reg("a"), kp.Abs(kp.Reg("b")), kp.Reg("c"), kp.Reg("d")),), "Abs only"),
    (tuple(kp.Mac(kp.Reg(f"r{k}"), kp.Const(k + 7), ONE, ZERO, 0, 35) for k in range(130)),
     "register file words"),
    ((kp.Mac(kp.Reg("x"), kp.CordicOut(0, "mag"), kp.Const(2), ZERO, 0, 35),), "Const\\(1\\) and shift 0"),
    ((kp.Mac(kp.Reg("x"), kp.CordicOut(1, "mag"), ONE, ZERO, 3, 35),), "Const\\(1\\) and shift 0"),
    ((kp.Mac(kp.Reg("x"), kp.DivOut(), ONE, ZERO, 2, 35),), "DivOut needs shift 0"),
    ((kp.Mac(kp.Reg("x"), ONE, kp.DivOut(), ZERO, 0, 35),), "A operands only"),
])
def test_refused_programs(sample, match):
    with pytest.raises(ValueError, match=match):
        compile_program(kp.Program("bad", (), sample))


def test_lowering_keeps_results_and_merges_shifts():
    """lower(): every rescaled op computes the same product window (v 2^k at shift s + k),
    the magnitude reads shift by the guard, and the seed program needs 5 product shifts; its
    compiled form 3 at the window multiplexer and a fine offset in the accumulate stage."""
    low = lower(kp.SEED)
    pairs = list(zip(_macs(kp.SEED.reset + kp.SEED.sample), _macs(low.reset + low.sample)))
    assert len(pairs) == sum(1 for _ in _macs(kp.SEED.reset + kp.SEED.sample))
    for src, op in pairs:
        sh = src.shift.base + kp.DT_EXTRA[0] if isinstance(src.shift, kp.DtShift) else src.shift
        if isinstance(src.a, kp.CordicOut) and src.a.what == "mag":
            sh = kp.CORDIC_GUARD            # the raw x with its guard bits, rounded by the MAC
        (f0, f1) = ("b", "a") if isinstance(src.b, kp.Const) else ("a", "b")
        k = op.shift - sh
        assert k >= 0 and getattr(op, f1) == getattr(src, f1)
        assert getattr(op, f0) == getattr(src, f0) if k == 0 else \
            getattr(op, f0).value == getattr(src, f0).value << k
        assert (op.dst, op.c, op.width, op.sub) == (src.dst, src.c, src.width, src.sub)
    # compiled, Conv and Scale are read 17 and 9 bits up: the conversions shift by 26 more
    # (0 -> 26, 8 -> 34), and 26 = 24 + 2, 36 = 34 + 2 leave 3 window inputs
    c = compile_program(kp.SEED)
    assert (c.shifts, c.fine, c.conv_lsb, c.scale_lsb) == ((0, 24, 34), 2, 17, 9)
    ops = [f for f in c.code if f.get("issue")]
    assert {c.shifts[f.get("sh", 0)] + c.fine * f.get("fine", 0) for f in ops} == {0, 24, 26, 34, 36}
    low = lower(kp.SEED, 17, 9)
    for src, op in zip(_macs(kp.SEED.reset + kp.SEED.sample), _macs(low.reset + low.sample)):
        if isinstance(src.a, kp.Conv):
            assert op.shift == src.shift + 26 and (op.a, op.b) == (src.a, src.b)


def test_split_shifts_covers_every_shift_with_the_fewest_coarse_ones():
    from gateware.kalman_compiler import _split_shifts
    assert _split_shifts((0, 8, 15, 16, 19, 23, 29, 30, 31, 32, 33, 34, 37, 38, 45)) == (
        (0, 8, 15, 19, 23, 29, 31, 33, 37, 45), 1)
    assert _split_shifts((3, 5, 7, 9)) == ((3, 7), 2)        # a chain needs every other one
    assert _split_shifts((4,)) == ((4,), 0)
    for shifts in [(0, 8, 24, 34, 36), (1, 2, 3, 10, 20, 21)]:
        coarse, d = _split_shifts(shifts)
        assert set(shifts) <= set(coarse) | {x + d for x in coarse} and set(coarse) <= set(shifts)


def test_fields_grow_with_the_program():
    """A program beyond the seed's register file / 256 instructions / 16 coarse shifts gets wider
    fields; the seed keeps the narrow ones (its microcode is unchanged)."""
    from gateware.kalman_compiler import ADDR_W, PC_W, SH_W
    seed = compile_program(kp.SEED)
    assert (seed.addr_w, seed.pc_w, seed.sh_w) == (ADDR_W, PC_W, SH_W)
    ops = tuple(kp.Mac(kp.Reg(f"r{k}"), kp.Reg(f"s{k}"), kp.Reg(f"t{k}"), kp.Const(0), k % 34, 35)
                for k in range(50))
    c = compile_program(kp.Program("big", (), ops * 8))
    assert c.addr_w == 8 and c.pc_w == 9 and c.sh_w == 5
    assert len(c.init) == 256 and c.instr.size > seed.instr.size
