"""The --kalman board run's attitude check: the FPGA's attitude frames against the bit-exact
model, the float "seed" filter (sim.seed_filter, the host's) and the motion's ground truth.

The model is driven as the relay drives its datapath: with the frames the relay's framer
accepted (gateware.framer.FramerModel, bit-exact, fed with the IMU bytes the PC got: the relay's
framer watches exactly those), with the framer's gap flag (the first frame after reset, any
frame after a counter skip or a resync), the rate and sensitivity in force when each sample
arrives (the configuration byte, sent by the button before the IMU streams, applies from the
first sample), dt = counter step / rate. On a clean line those are the frames the IMU sent; with
--faults a frame the framer accepted with damaged samples or counter is what the datapath (and
so the model) computed from. The float filter and the ground truth are compared on the attitude
frames whose input is a frame the IMU sent, intact.
"""
import math

import numpy as np

from protocol import COUNTER_MODULO, RATES_HZ, SENSITIVITIES_G
from protocol.attitude import ANGLE_LSB_RAD, STATUS_GAP

__all__ = ["attitude_summary", "seed_axis_dt"]

DEG = 180 / math.pi


def _steps(counters):
    from gateware.kalman_model import counter_step
    out, prev = [], None
    for c in counters:
        out.append(counter_step(int(c), prev))
        prev = int(c)
    return out


def _model_outputs(seen, rate_index, sens_index):
    """The bit-exact model's output per frame in `seen` [(counter, samples, gap)]."""
    from gateware.kalman_model import KalmanModel
    model = KalmanModel(rate_index=rate_index, sensitivity_index=sens_index)
    return [model.step(int(c), [int(v) for v in s], gap=bool(g)) for c, s, g in seen]


def framer_inputs(pc_bytes):
    """[(counter, samples, gap)] of the frames the relay's framer accepted, from the PC stream
    (its attitude and status frames taken out: what remains is the bytes the framer saw)."""
    from gateware.framer import FramerModel
    from sim.accounting import imu_part
    fm = FramerModel().feed(imu_part(pc_bytes))
    return [(c, tuple(s), g) for _, c, s, g in fm.frames]


def seed_axis_dt(dt):
    """A `seed_axis` for sim.kalman_reference.float_reference: the host's streaming "seed"
    filter (sim.seed_filter.SeedKalman) with the datapath's dt schedule, dt[i] seconds before
    sample i (counter step / rate), whatever rate it is called with."""
    def seed_axis(z, w, rate_hz):
        from sim.seed_filter import SeedKalman
        k = SeedKalman(rate_hz)
        angle, bias = np.empty(len(z)), np.empty(len(z))
        for i, (zi, wi) in enumerate(zip(z, w)):
            k.dt = float(dt[i])
            angle[i] = k.update(float(zi), float(wi))
            bias[i] = k.bias
        return angle, bias
    return seed_axis


def _align(att_counter, counters):
    """Index into `counters` (the IMU frames, in order) of each attitude frame: the next
    IMU frame with its counter, so that counter wrap-around cannot mismatch."""
    idx, j = [], 0
    for c in att_counter:
        while j < len(counters) and counters[j] != c:
            j += 1
        if j == len(counters):
            raise ValueError(f"attitude frame for counter {int(c)} follows no IMU frame")
        idx.append(j)
        j += 1
    return np.array(idx, dtype=np.int64)


def attitude_summary(imu_bytes, pc_bytes, sc, truth):
    """Figures of the attitude frames in `pc_bytes`; `imu_bytes` is what the IMU sent (the
    datapath's input), `truth` the run's ground truth per sent frame (protocol.log format)."""
    from sim.kalman_reference import float_reference
    from sim.accounting import imu_part
    from protocol.decode import decode_bytes
    rate_index, sens_index = RATES_HZ.index(int(sc.rate)), SENSITIVITIES_G.index(sc.sensitivity)
    imu = decode_bytes(imu_bytes)
    pc = decode_bytes(pc_bytes)
    counters = imu.counter.astype(np.int64)
    seen = framer_inputs(pc_bytes)
    model = _model_outputs(seen, rate_index, sens_index)
    fpga = list(zip(*(a.astype(np.int64).tolist() for a in
                      (pc.att_counter, pc.att_pitch, pc.att_roll, pc.att_pitch_bias,
                       pc.att_roll_bias, pc.att_status))))
    att_counter = pc.att_counter.astype(np.int64)
    at = _align(att_counter, np.array([c for c, _, _ in seen], dtype=np.int64))
    mismatches = sum(f != model[i] for f, i in zip(fpga, at))
    # attitude frames computed from a frame the IMU sent, intact: the ones compared with the
    # float filter and the truth (all of them on a clean line)
    sent = {}
    for j, (c, smp) in enumerate(zip(counters.tolist(), map(tuple, imu.samples.tolist()))):
        sent.setdefault((c, smp), []).append(j)
    pairs, used = [], -1
    for k, i in enumerate(at):
        c, smp, _ = seen[i]
        j = next((j for j in sent.get((int(c), tuple(int(v) for v in smp)), ()) if j > used), None)
        if j is not None:
            pairs.append((k, j))
            used = j
    keep = np.array([k for k, _ in pairs], dtype=np.int64)
    idx = np.array([j for _, j in pairs], dtype=np.int64)
    pitch = pc.att_pitch.astype(np.float64)[keep] * ANGLE_LSB_RAD
    roll = pc.att_roll.astype(np.float64)[keep] * ANGLE_LSB_RAD
    fp, fr, _, _ = float_reference(imu.samples, rate_index, sens_index,
                                 
                                   seed_axis=seed_axis_dt(np.array(_steps(counters)) / sc.rate))
    # the attitude frame rounds the angle to its int16 LSB (0.0055 deg); the float filter's
    # angle is compared unrounded, so that half LSB is part of the error
    t_pitch, t_roll = np.asarray(truth["pitch"]), np.asarray(truth["roll"])
    n = len(idx)

    def stats(err):                    # angles wrap (binary angles): the error is within +-180
        err = np.abs((err + math.pi) % (2 * math.pi) - math.pi) * DEG
        return (round(float(err.max()), 5) if n else None,
                round(float(np.sqrt(np.mean(err ** 2))), 5) if n else None)
    fm_p, _ = stats(pitch - fp[idx])
    fm_r, _ = stats(roll - fr[idx])
    tm_p, tr_p = stats(pitch - t_pitch[idx])
    tm_r, tr_r = stats(roll - t_roll[idx])
    sm_p, sr_p = stats(fp[idx] - t_pitch[idx])
    sm_r, sr_r = stats(fr[idx] - t_roll[idx])
    return {
        "attitude_frames": len(fpga), "attitude_frames_compared": n,
        "imu_frames_in": len(seen),
        "attitude_status_gap": int(np.count_nonzero(pc.att_status & STATUS_GAP)),
        "fpga_vs_model_mismatches": int(mismatches),
        "fpga_vs_float_max_deg": {"pitch": fm_p, "roll": fm_r},
        "fpga_vs_truth_rms_deg": {"pitch": tr_p, "roll": tr_r},
        "fpga_vs_truth_max_deg": {"pitch": tm_p, "roll": tm_r},
        # the float filter's own error: what the FPGA's error against truth should be
        "float_vs_truth_rms_deg": {"pitch": sr_p, "roll": sr_r},
        "float_vs_truth_max_deg": {"pitch": sm_p, "roll": sm_r},
        "stream_identical_without_attitude": imu_part(pc_bytes) == bytes(imu_bytes),
    }
