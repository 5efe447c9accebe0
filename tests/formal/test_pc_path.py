"""Byte path to the PC (the relay's receive step, a 4-deep SyncFIFOBuffered, FrameBoundaryMerge
with 3-byte attitude frames): bounded model check, depth 16 (16 clocks: up to 16 bytes
offered, enough to fill the FIFO, overflow it and drain it, and to send and drop attitude
frames), with the stream rules on the PC side. Mutants (the merge's without the harness's
invariants on its registers, so that a contract assertion is what fails): an offered attitude
byte withdrawn when an IMU byte arrives (the merge before the fix), the gap kept after an IMU
byte (an attitude frame started inside an IMU frame), IMU bytes swallowed while a dropped
frame drains; bytes with a framing error stored. And the merge alone (MergeStreamHarness):
its `o` keeps the stream rules in every reachable state (k-induction), with the same
withdrawing mutant."""
import pytest

from gateware.formal.pc_merge import MergeStreamHarness
from gateware.formal.pc_path import PCPathHarness
from gateware.pc_merge import FrameBoundaryMerge
from gateware.relay import IMURelay

from .conftest import check
from .jobs import job
from .mutants import mutant

pytestmark = pytest.mark.formal

DEPTH = 16
NO_GAP = mutant(FrameBoundaryMerge, "with m.Elif(self.imu_byte):", "with m.Elif(0):")
SWALLOWS = mutant(FrameBoundaryMerge, "m.d.comb += self.att.ready.eq(1)\n        with m.If(att_taken):",
                  "m.d.comb += [self.att.ready.eq(1), self.imu.ready.eq(1)]\n        with m.If(att_taken):")
WITHDRAWS = mutant(FrameBoundaryMerge, "# offered: the frame is committed (stream rules)\n"
                   "            m.d.sync += left.eq(self.frame_len)", "\n            pass")
STORES_ERRORS = mutant(IMURelay, "write = rx.o.valid & ~bad", "write = rx.o.valid",
                       method="_receive_into")

JOBS = [
    job("pc_path.bmc", lambda: PCPathHarness(), "bmc", DEPTH),
    job("pc_path.cover", lambda: PCPathHarness(invariants=False), "cover", DEPTH),
    # docs/formal.md, finding 1 (fixed): the old merge withdrew an offered attitude byte when an
    # IMU byte arrived first; the bmc above now asserts the stream rules on `o`
    # the merge alone, any inputs within the stream rules: o keeps them, in every state
    job("pc_merge.stream_rules", lambda: MergeStreamHarness(), "prove", 2),
    job("pc_merge.stream_rules_nodrop", lambda: MergeStreamHarness(drop=False), "prove", 2),
    job("pc_merge.cover", lambda: MergeStreamHarness(), "cover", 8),
    job("pc_merge.mutant_withdraws", lambda: MergeStreamHarness(merge_cls=WITHDRAWS), "bmc", 8,
        "FAIL"),
    job("pc_path.mutant_withdraws", lambda: PCPathHarness(merge_cls=WITHDRAWS, invariants=False), "bmc", DEPTH,
        "FAIL"),
    job("pc_path.mutant_no_gap", lambda: PCPathHarness(merge_cls=NO_GAP, invariants=False), "bmc", DEPTH,
        "FAIL"),
    job("pc_path.mutant_swallows", lambda: PCPathHarness(merge_cls=SWALLOWS, invariants=False), "bmc", DEPTH,
        "FAIL"),
    job("pc_path.mutant_stores_errors",
        lambda: PCPathHarness(receive_into=STORES_ERRORS._receive_into), "bmc", DEPTH, "FAIL"),
]


@pytest.mark.parametrize("job", JOBS)
def test_pc_path(sby, job):
    check(sby, job)
