"""Inertial data in SI units as the Atomic IMU would have digitised it: raw counts.

`si_to_counts` inverts the datapath's default conversion (the unit's scales from protocol:
zero at mid-scale, the thesis's volts-per-unit figures, the body axes of protocol.BODY_ACC /
BODY_GYRO): the MMA7260Q accelerometer at a sensitivity setting (6 g: its widest range), the
LISY300AL gyros, each value rounded to a 10-bit count (an ADC whose half-LSB offset the zero
calibration has removed) and saturated to 0..1023, as the unit clips. `resample` puts a
recording on the unit's sample grid (linear interpolation), `broad_counts` does both to a
BROAD trial (Laidig et al., "BROAD - A Benchmark for Robust Inertial Orientation Estimation",
Data 6(7), 2021, CC BY 4.0) and carries its ground truth along.
"""
import math

import numpy as np

from gateware.kalman_program import ACC_SCALE_DEFAULT, GYRO_SCALE_DEFAULT
from protocol import BODY_ACC, BODY_GYRO, RATES_HZ, SAMPLE_MAX, SENSITIVITIES_G, STANDARD_GRAVITY
from protocol.calibration import ACC_SCALE_LSB_G, GYRO_SCALE_LSB_TURN_S, REG, REG_RESET

__all__ = ["si_to_counts", "resample", "broad_counts"]


def si_to_counts(acc, gyr, sensitivity_g=6.0):
    """(N, 6) int64 counts in wire order from body-frame acc (N, 3) m/s^2 and gyr (N, 3)
    rad/s. `sensitivity_g` one of protocol.SENSITIVITIES_G. Also returns the per-channel
    count of saturated samples."""
    if sensitivity_g not in SENSITIVITIES_G:
        raise ValueError(f"sensitivity_g must be one of {SENSITIVITIES_G}, got {sensitivity_g!r}")
    acc = np.asarray(acc, float) / STANDARD_GRAVITY
    gyr = np.asarray(gyr, float)
    s = SENSITIVITIES_G.index(sensitivity_g)
    g_per_count = ACC_SCALE_DEFAULT[s] * ACC_SCALE_LSB_G
    rad_s_per_count = GYRO_SCALE_DEFAULT * GYRO_SCALE_LSB_TURN_S * 2 * math.pi
    ideal = np.empty((len(acc), 6))
    for j, (ch, sg) in enumerate(BODY_ACC):
        ideal[:, ch] = REG_RESET[REG["acc_offset_ax"] + ch] / 64 + sg * acc[:, j] / g_per_count
    for k, (ch, sg) in enumerate(BODY_GYRO):
        ideal[:, ch] = 512 + sg * gyr[:, k] / rad_s_per_count
    raw = np.rint(ideal)
    clipped = (raw < 0) | (raw > SAMPLE_MAX)
    return np.clip(raw, 0, SAMPLE_MAX).astype(np.int64), clipped.sum(axis=0)


def resample(x, rate_in, rate_out):
    """Rows of x (N, ...) sampled at rate_in, linearly interpolated at rate_out."""
    x = np.asarray(x, float)
    t_in = np.arange(len(x)) / rate_in
    t_out = np.arange(int(math.floor(t_in[-1] * rate_out)) + 1) / rate_out
    flat = x.reshape(len(x), -1)
    out = np.stack([np.interp(t_out, t_in, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    return out.reshape((len(t_out),) + x.shape[1:])


def broad_counts(acc, gyr, up_true, movement, rate_hz, unit_rate=300, sensitivity_g=6.0):
    """A BROAD trial on the unit's grid: dict(raw (M, 6) counts, up (M, 3) true "up" in the
    sensor frame, movement (M,) bool, rate_index, sensitivity_index, clipped per channel)."""
    if unit_rate not in RATES_HZ:
        raise ValueError(f"unit_rate must be one of {RATES_HZ}, got {unit_rate!r}")
    a = resample(acc, rate_hz, unit_rate)
    w = resample(gyr, rate_hz, unit_rate)
    up = resample(up_true, rate_hz, unit_rate)
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    mv = resample(np.asarray(movement, float), rate_hz, unit_rate) > 0.5
    raw, clipped = si_to_counts(a, w, sensitivity_g)
    return dict(raw=raw, up=up, movement=mv, rate_index=RATES_HZ.index(unit_rate),
                sensitivity_index=SENSITIVITIES_G.index(sensitivity_g), clipped=clipped)
