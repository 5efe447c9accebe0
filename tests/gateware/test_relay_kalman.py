"""IMURelay(kalman=True) in the Amaranth simulator: attitude frames between IMU frames."""
import random

import pytest

from gateware.kalman_model import KalmanModel
from gateware.config import ConfigError, RelayConfig
from gateware.relay import IMURelay
from protocol.decode import decode_bytes
from protocol import config_byte, encode_frame
from protocol.attitude import Attitude, encode_attitude
from protocol.calibration import REG, encode_calibration
from protocol.status import STATUS_LEN

from sim.testbench import LineMonitor, drive_line, line_transitions, run_sim

CLK = 1_000_000
BAUD = 62_500                 # 16 clocks per bit on both links
CPB = CLK / BAUD
RATE = 150                    # frames/s the scaled board is built for
PERIOD = CLK / RATE           # clocks per frame period


def relay(**status):
    return IMURelay(RelayConfig(clk_freq=CLK, imu_baud=BAUD, pc_baud=BAUD, debounce_ms=0.1,
                                kalman=True, max_frame_rate=RATE, **status))


def frames(rng, n):
    return [(c, [rng.randrange(300, 724) for _ in range(6)]) for c in range(n)]


def run_board(pc_bytes, imu_frames, period, tail=0, **status):
    """pc_bytes on pc_rx first, then the frames on imu_rx one per `period` clocks, then at
    least `tail` clocks."""
    dut = relay(**status)
    mon = LineMonitor(dut.pc_tx)
    seen = {}

    async def main(ctx):
        now = await drive_line(ctx, dut.pc_rx, line_transitions(pc_bytes, CPB, start=10))
        start = now + 20 * CPB
        for i, (c, s) in enumerate(imu_frames):
            line = line_transitions(encode_frame(c, s), CPB, start=start + i * period - now)
            now += await drive_line(ctx, dut.imu_rx, line)
        # the last attitude frame, behind at most one attitude frame's worth of IMU bytes
        await ctx.tick().repeat(int(max(period, 32 * 10 * CPB, tail)))
        seen.update(sent=ctx.get(dut.pc_merge.att_sent), dropped=ctx.get(dut.pc_merge.att_dropped),
                    good=ctx.get(dut.framer.good_frames), cal=ctx.get(dut.calib_command.good))

    run_sim(dut, main, processes=[mon.process])
    out = mon.decode(CPB)
    assert not any(err for _, err in out)
    return bytes(b for b, _ in out), seen


def expected_stream(imu_frames, model):
    out = b""
    for i, (c, s) in enumerate(imu_frames):     # the framer flags its first frame as a gap
        out += encode_frame(c, s) + encode_attitude(Attitude(*model.step(c, s, gap=i == 0)))
    return out


def test_attitude_frame_follows_each_imu_frame_bit_exact():
    rng = random.Random(3)
    imu = frames(rng, 5)
    cfg = bytes((config_byte(1, 3),))            # 2 g, 300 Hz: the datapath's dt and scales
    pc, seen = run_board(cfg, imu, PERIOD)
    # the datapath takes the rate with each sample: the configuration byte's applies from the
    # first sample on
    model = KalmanModel(rate_index=3, sensitivity_index=1)
    assert pc == expected_stream(imu, model)
    assert seen == dict(sent=5, dropped=0, good=5, cal=0)


def test_calibration_command_writes_the_datapath_register():
    rng = random.Random(4)
    imu = frames(rng, 3)
    value = 530 << 6                             # gyro zero-rate offset, Q10.6 counts
    cmd = encode_calibration("gyro_offset_pitch", value)
    pc, seen = run_board(cmd, imu, PERIOD)
    model = KalmanModel(rate_index=0, sensitivity_index=0)   # the IMU's power-up settings
    model.write(REG["gyro_offset_pitch"], value)
    assert pc == expected_stream(imu, model)
    assert seen["cal"] == 1


def test_back_to_back_imu_frames_are_never_split_or_delayed_away():
    """At full IMU line load: every IMU byte still goes out, in order, and no attitude byte
    lands inside an IMU frame. The first attitude frame goes out in the gap after the first
    IMU frame (the IMU bytes then queue behind it in the FIFO), each later one finds the next
    IMU frame already begun and is dropped at once (the datapath never waits), the last goes
    out after the stream ends."""
    rng = random.Random(5)
    imu = frames(rng, 6)
    frame_clocks = 16 * 10 * CPB
    pc, seen = run_board(b"", imu, frame_clocks)
    log = decode_bytes(pc)
    assert [int(c) for c in log.counter] == [c for c, _ in imu]
    assert log.stats.bad_frames == 0 and log.stats.skipped_bytes == 0
    imu_only = bytearray(pc)
    for off in sorted(log.att_offset, reverse=True):
        del imu_only[off:off + 15]
    assert bytes(imu_only) == b"".join(encode_frame(c, s) for c, s in imu)
    assert (seen["sent"], seen["dropped"]) == (2, 4) == (len(log.att_offset), 6 - 2)


def test_attitude_and_status_frames_share_the_pc_link():
    """--kalman --status (status every 11 ms and on a request byte): the PC stream is the IMU
    stream with whole attitude and status frames between IMU frames; every attitude frame sent
    is the model's; every status frame decodes (CRC good), none lost (consecutive sequence
    numbers), and counts exactly the IMU and attitude frames before it on the stream."""
    rng = random.Random(6)
    imu = frames(rng, 4)
    cfg = bytes((config_byte(1, 3), 0x05))       # 2 g, 300 Hz, then a status request
    pc, seen = run_board(cfg, imu, PERIOD, tail=2 * PERIOD, status=True, status_period_s=0.011)
    log = decode_bytes(pc)
    assert [int(c) for c in log.counter] == [c for c, _ in imu]
    # nothing skipped but, at the end, the start of a periodic status frame still on the wire
    end = max(int(log.status_offset[-1]) + STATUS_LEN, int(log.att_offset[-1]) + 15)
    assert pc[end:] == b"" or (pc[end] == 0x53 and len(pc) - end < STATUS_LEN)
    assert log.stats.bad_frames == 0 and log.stats.skipped_bytes == len(pc) - end
    from sim.accounting import imu_part
    assert imu_part(pc[:end]) == b"".join(encode_frame(c, s) for c, s in imu)
    model = KalmanModel(rate_index=3, sensitivity_index=1)
    want = {c: Attitude(*model.step(c, s, gap=i == 0)) for i, (c, s) in enumerate(imu)}
    got = [f for f in log.frames() if isinstance(f, Attitude)]
    assert got and all(a == want[a.counter] for a in got)
    assert seen["sent"] == len(got) and seen["sent"] + seen["dropped"] == len(imu)
    assert [st.seq for st in log.status] == list(range(len(log.status))) and len(log.status) >= 3
    for off, st in zip(log.status_offset.tolist(), log.status):
        assert st.counters["framer_good"] == sum(int(o) < off for o in log.offset)
        assert st.counters["att_sent"] == sum(int(o) < off for o in log.att_offset)
        assert st.counters["att_sent"] + st.counters["att_dropped"] <= st.counters["framer_good"]
    assert log.status[-1].counters["att_dropped"] == seen["dropped"]


@pytest.mark.parametrize("rate, pc_baud, ok", [(300, 115200, True), (500, 115200, False),
                                               (500, 460800, True), (720, 6e6, False)])
def test_build_refuses_rates_that_cannot_fit(rate, pc_baud, ok):
    args = dict(clk_freq=100e6, imu_baud=115200, pc_baud=pc_baud, kalman=True,
                max_frame_rate=rate)
    if ok:
        RelayConfig(**args)
        RelayConfig(**{**args, "kalman": False})
    else:
        with pytest.raises(ConfigError, match="--max-frame-rate"):
            RelayConfig(**args)
        RelayConfig(**{**args, "kalman": False})     # only the datapath needs the time
