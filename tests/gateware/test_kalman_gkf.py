# amaranth: UnusedElaboratable=no
"""The gkf datapath program: its parameters against the host's, its bit-exact model against
the float transcription (sim.gkf_reference) and that against the host's gkf kernel, the
gateware against the model in the Amaranth simulator (short; Verilator: test_kalman_verilator)."""
import numpy as np
import pytest

from gateware.config import kalman_cycles_per_sample
from gateware.kalman import KalmanDatapath
from gateware.kalman_compiler import compile_program
from gateware.kalman_gkf import (GKF, GKF_ATOMIC, GKF_ATOMIC_PARAMS, GKF_MEMS_PARAMS,
                                 GKF_PROGRAM_PARAMS)
from gateware.kalman_model import KalmanModel
from protocol import RATES_HZ
from protocol.attitude import ANGLE_LSB_RAD, STATUS_GAP, program_of
from protocol.calibration import REG
from sim.gkf_reference import gkf_float

from .kalman_vectors import motion_counts, random_counts
from .stream_helpers import feed_datapath


def run_model(raw, rate_index=3, sens=0, writes=None, gaps=None, program=GKF):
    m = KalmanModel(rate_index, sens, program=program)
    out = []
    for n, row in enumerate(raw.tolist()):
        for addr, value in (writes or {}).get(n, ()):
            m.write(addr, value)
        out.append(m.step(n & 0x7FFF, row, bool(gaps is not None and gaps[n])))
    return np.array(out)


def run_dut(raw, rate_index=3, sens=0, writes=None, gaps=None):
    """Results and, per sample, (clocks to the result, clocks until ready for the next)."""
    results, lat = feed_datapath(KalmanDatapath(GKF), raw, rates=rate_index, sens=sens,
                                 writes=writes, gaps=gaps, busy=True)
    return np.array(results), lat


def test_parameters_are_the_hosts():
    """gkf: host.attitude.GKF_PARAMS (GkfTilt's default); gkf-atomic: the host's parameters
    from the Atomic IMU's noise figures (sensor="atomic-imu") at 1.5 g."""
    from host.attitude import GKF_PARAMS
    from host.attitude.noise import atomic_imu_noise, gkf_params_from_noise
    for hz in RATES_HZ:
        host = gkf_params_from_noise(atomic_imu_noise(hz, 1.5))
        for k, v in GKF_ATOMIC_PARAMS[hz].items():
            assert v == pytest.approx(host[k], rel=1e-5), (hz, k)
        assert all(GKF_MEMS_PARAMS[hz][k] == GKF_PARAMS[k] for k in GKF_MEMS_PARAMS[hz])


def test_both_parameter_tables_run_the_same_schedule():
    """gkf and gkf-atomic differ only in constants and P's formats (a few product shifts): same
    microcode timing (so one latency measurement and one cycle bound hold for both), different
    status bits."""
    a, b = compile_program(GKF), compile_program(GKF_ATOMIC)
    timing = lambda c: [tuple(f.get(k, 0) for k in ("issue", "ctrl", "target", "cin", "dstart"))  # noqa: E731
                        for f in c.code]
    assert timing(a) == timing(b) and a.init != b.init
    assert program_of(GKF.status) == "gkf" and program_of(GKF_ATOMIC.status) == "gkf-atomic"


def angle_err_deg(res, col, ref):
    e = np.degrees(res[:, col] * ANGLE_LSB_RAD - ref)
    return (e + 180) % 360 - 180


@pytest.mark.parametrize("rate_index,sens,program,bound", [
    (3, 0, GKF_ATOMIC, (0.01, 0.004)), (3, 0, GKF, (0.01, 0.004)), (0, 1, GKF, (0.01, 0.004))])
def test_model_follows_float(rate_index, sens, program, bound):
    """The fixed-point program against its float transcription on the same counts (max, RMS
    deg): the int16 output rounding plus a few 1e-3 deg (docs/kalman.md, gkf error budget)."""
    raw = motion_counts(1200, RATES_HZ[rate_index], seed=2)
    res = run_model(raw, rate_index, sens, program=program)
    fp, fr, *_ = gkf_float(raw, rate_index, sens, params=GKF_PROGRAM_PARAMS[program.name])
    for col, ref in ((1, fp), (2, fr)):
        e = angle_err_deg(res, col, ref)
        assert np.max(np.abs(e)) < bound[0] and np.sqrt(np.mean(e ** 2)) < bound[1]
    assert all(program_of(s) == program.name for s in res[:, 5])


def test_float_is_the_hosts_gkf_without_rest():
    """sim.gkf_reference against host.attitude's kernel with the same parameters and rest
    detection off (the program's one structural difference): the same filter."""
    from host.attitude import GkfTilt
    from sim.gkf_reference import counts_to_si
    raw = motion_counts(1200, 300, seed=4)
    acc_g, gyr = counts_to_si(raw)
    host = GkfTilt(300.0, noise=None, rest_time=1e9, **GKF_ATOMIC_PARAMS[300]).update_many(
        acc_g * 9.80665, gyr)
    fp, fr, *_ = gkf_float(raw, params=GKF_ATOMIC_PARAMS)
    for ours, theirs in ((fp, host.pitch), (fr, host.roll)):
        e = np.degrees(ours - theirs)
        assert np.max(np.abs(e)) < 0.02 and np.sqrt(np.mean(e ** 2)) < 0.005


def test_gateware_bit_exact_random_gaps_calibration():
    raw = np.concatenate((motion_counts(24, seed=5), random_counts(16, seed=6)))
    gaps = np.random.default_rng(7).random(len(raw)) < 0.15
    writes = {10: [(REG["gyro_offset_yaw"], 530 << 6), (REG["acc_scale_az"], 9000)],
              30: [(REG["acc_min"], 0xFFFF)]}
    hw, lat = run_dut(raw, 3, 0, writes, gaps)
    sw = run_model(raw, 3, 0, writes, gaps)
    assert hw.tolist() == sw.tolist()
    assert all(program_of(s) == "gkf" for s in sw[:, 5]) and any(s & STATUS_GAP for s in sw[:, 5])
    # the relay's fit check uses this bound for the gkf program
    assert max(b for _, b in lat) <= kalman_cycles_per_sample("gkf")
    print("gkf latency", min(c for c, _ in lat), max(c for c, _ in lat), "busy", max(b for _, b in lat))


def test_broad_in_counts_model_within_0_05_deg_of_float():
    """15 s of BROAD's tapping trial (movement phase) in Atomic IMU counts at 6 g: each gkf
    program's model within 0.05 deg RMS of its float transcription on the same counts.
    BROAD: Laidig, Caruso, Cereatti, Seel, Data 6(7) 2021, doi:10.3390/data6070072, CC BY 4.0."""
    from bench.broad import default_data_dir, load
    from host.attitude import up_from_quaternion
    from sim.broad_counts import broad_counts
    path = default_data_dir() / "25_disturbed_tapping_B.hdf5"
    if not path.exists():
        pytest.skip(f"BROAD trial {path} not found (set BROAD_DATA_DIR to the folder holding it)")
    d = load(path)
    b = broad_counts(d["acc"], d["gyr"], up_from_quaternion(d["quat"]), d["movement"], d["rate"])
    start = int(np.argmax(b["movement"]))
    raw = b["raw"][max(0, start - 1500):start + 3000]      # 5 s before the movement, 10 s in
    for program in (GKF, GKF_ATOMIC):
        res = run_model(raw, b["rate_index"], b["sensitivity_index"], program=program)
        fp, fr, *_ = gkf_float(raw, b["rate_index"], b["sensitivity_index"],
                               params=GKF_PROGRAM_PARAMS[program.name])
        for col, ref in ((1, fp), (2, fr)):
            assert np.sqrt(np.mean(angle_err_deg(res, col, ref) ** 2)) < 0.05


def test_window_overflow_and_nonpositive_divisor_match_the_gateware():
    """What hostile data can drive a program to: a product window beyond WINDOW_W bits and a
    divisor <= 0. The model follows the datapath there too (found on Verilator with the gkf
    program on random counts)."""
    import gateware.kalman_program as kp
    one, zero, R = kp.Const(1), kp.Const(0), kp.Reg
    big = (1 << 34) - 1
    sample = (kp.Mac(R("w"), kp.Const(big), kp.Const(big), zero, 3, 35),
              kp.Mac(kp.Out(0), R("w"), one, zero, 19, 16),
              kp.Mac(R("v"), kp.Const(-big), kp.Const(big // 3), kp.Const(12345), 30, 35),
              kp.Mac(kp.Out(1), R("v"), one, zero, 19, 16),
              kp.Mac(R("n"), kp.Step(), kp.Const(-3), zero, 0, 35),
              kp.DivStart(kp.Const(5), R("n")), kp.DivWait(),
              kp.Mac(R("q2"), kp.DivOut(), one, zero, 0, 35),
              kp.Mac(kp.Out(2), R("q2"), one, zero, 20, 16),
              kp.DivStart(kp.Const(-7), R("z")), kp.DivWait(),
              kp.Mac(R("q3"), kp.DivOut(), one, zero, 0, 35),
              kp.Mac(kp.Out(3), R("q3"), one, zero, 20, 16), kp.Output())
    prog = kp.Program("seed", (kp.Mac(R("z"), zero, zero, zero, 0, 35),), sample)
    raw = np.full((3, 6), 512)
    m = KalmanModel(3, 0, program=prog)
    sw = [m.step(n, row) for n, row in enumerate(raw.tolist())]
    hw, _ = feed_datapath(KalmanDatapath(prog), raw)
    assert hw == sw
