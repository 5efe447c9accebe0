"""Float transcription of the "gkf" datapath program (gateware.kalman_gkf), the reference its
bit-exact model (gateware.kalman_model) is checked against, and the bridge to the host's
default filter (host.attitude._gkf): the same filter, written like the host kernel, with the
program's documented differences (no rest detection; first-order correction of q and of the
low-pass states; third-order exp for the prediction; one Newton step for every
normalisation; dt = counter step / rate). bench.kalman_gkf measures both gaps.

counts_to_si(raw, ...) converts raw counts with the datapath's calibration registers to the
body-frame (acc in g, gyr in rad/s) both filters see.
"""
import math

import numpy as np

from gateware.kalman_gkf import GKF_ACC_MAG_GAIN, GKF_BIAS0, GKF_MEMS_PARAMS, GKF_TILT0, butterworth
from gateware.kalman_program import ACC_SCALE_DEFAULT, GYRO_SCALE_DEFAULT
from protocol import BODY_ACC, BODY_GYRO, COUNTER_MODULO, RATES_HZ
from protocol.calibration import (ACC_SCALE_LSB_G, GYRO_SCALE_LSB_TURN_S, N_REGISTERS, REG,
                                  REG_RESET)

__all__ = ["counts_to_si", "gkf_float", "GkfFloat"]

_GYRO_REGS = (("gyro_offset_roll", "gyro_scale_roll"), ("gyro_offset_pitch", "gyro_scale_pitch"),
              ("gyro_offset_yaw", "gyro_scale_yaw"))


def counts_to_si(raw, sensitivity_index=0, regs=None):
    """(acc (N, 3) in g, gyr (N, 3) in rad/s) in the body frame, as the datapath converts."""
    raw = np.asarray(raw, dtype=np.float64)
    regs = [REG_RESET[a] for a in range(N_REGISTERS)] if regs is None else regs
    acc = np.empty((len(raw), 3))
    gyr = np.empty((len(raw), 3))
    for j, (ch, sg) in enumerate(BODY_ACC):
        scale = (regs[REG["acc_scale_ax"] + ch] or ACC_SCALE_DEFAULT[sensitivity_index]) * ACC_SCALE_LSB_G
        acc[:, j] = sg * (raw[:, ch] - regs[REG["acc_offset_ax"] + ch] / 64) * scale
    for k, ((ch, sg), (off, sc)) in enumerate(zip(BODY_GYRO, _GYRO_REGS)):
        scale = (regs[REG[sc]] or GYRO_SCALE_DEFAULT) * GYRO_SCALE_LSB_TURN_S * 2 * math.pi
        gyr[:, k] = sg * (raw[:, ch] - regs[REG[off]] / 64) * scale
    return acc, gyr


def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def _newton(v):
    return v * (1.5 - 0.5 * (v @ v))


class GkfFloat:
    """The gkf program's filter in float, one sample at a time: step(acc_g, gyr, steps) ->
    (gravity (3,), bias (3,), degenerate)."""

    def __init__(self, rate_hz=300, params=None, acc_min_g=REG_RESET[REG["acc_min"]] * 2.0 ** -12):
        p = (params or GKF_MEMS_PARAMS)[rate_hz]
        self.dt = 1.0 / rate_hz
        self.qg = p["gyro_noise"] ** 2 * self.dt
        self.qb = p["bias_walk"] ** 2 * self.dt
        self.r0 = p["acc_noise"] ** 2 / self.dt
        self.bw = butterworth(p["acc_tau"], rate_hz)
        self.acc_min = acc_min_g
        self.q = np.array([1.0, 0.0, 0.0, 0.0])
        self.b = np.zeros(3)
        self.P = np.diag([GKF_TILT0 ** 2] * 2 + [GKF_BIAS0 ** 2] * 3)
        self.s1 = np.zeros(3)
        self.s2 = np.zeros(3)
        self.started = self.lp_init = False

    def step(self, a, w, steps=1):
        a = np.asarray(a, float)
        an = math.sqrt(a @ a)
        ok = an >= self.acc_min
        if ok and not self.started:       # level on the first sample: shortest rotation
            qi = np.array([an + a[2], a[1], -a[0], 0.0])
            self.q = qi / math.sqrt(qi @ qi)
            self.started = True
        dt = steps * self.dt
        h = (np.asarray(w, float) - self.b) * dt / 2
        hn = h @ h
        dq = np.array([1 - hn / 2, *(h * (1 - hn / 6))])
        qw, qx, qy, qz = self.q = _newton(_qmul(self.q, dq))
        R = np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
                      [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
                      [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)]])
        F = np.eye(5)
        F[0:2, 2:5] = -dt * R[0:2]
        P = F @ self.P @ F.T
        P[[0, 1], [0, 1]] += steps * self.qg
        P[[2, 3, 4], [2, 3, 4]] += steps * self.qb
        self.P = P
        if ok:
            m = R @ a
            b0, b1, a1, a2 = self.bw
            if not self.lp_init:
                self.s1, self.s2 = (1 - b0) * m, (b0 - a2) * m
                self.lp_init = True
            y = b0 * m + self.s1
            self.s1 = b1 * m - a1 * y + self.s2
            self.s2 = b0 * m - a2 * y
            yn = math.sqrt(y @ y)
            mx, my = y[0] / yn, y[1] / yn
            r = self.r0 * (1 + GKF_ACC_MAG_GAIN * abs(an - 1.0)) ** 2
            x = np.zeros(5)
            for j, innov in ((0, my), (1, -mx)):
                s = P[j, j] + r
                k = P[:, j] / s
                x += k * (innov - x[j])
                P -= np.outer(k, P[j])
            tx, ty = x[0], x[1]
            dq = np.array([1.0, tx / 2, ty / 2, 0.0])
            self.q = _newton(_qmul(dq, self.q))
            for v in (self.s1, self.s2):
                vx, vy, vz = v
                v[:] = (vx + ty * vz, vy - tx * vz, vz - ty * vx + tx * vy)
            self.b = self.b + x[2:]
        qw, qx, qy, qz = self.q
        g = np.array([2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)])
        return g, self.b.copy(), not ok


def gkf_float(raw, rate_index=3, sensitivity_index=0, regs=None, counters=None, params=None):
    """The gkf program in float on raw counts (N, 6): (pitch, roll, bias_pitch, bias_roll,
    gravity (N, 3)) in rad and rad/s. counters: the frames' counters (default 0, 1, ...);
    params: per rate, as gateware.kalman_gkf.GKF_MEMS_PARAMS (the default, program "gkf") or
    GKF_ATOMIC_PARAMS ("gkf-atomic")."""
    acc, gyr = counts_to_si(raw, sensitivity_index, regs)
    regs = [REG_RESET[a] for a in range(N_REGISTERS)] if regs is None else regs
    f = GkfFloat(RATES_HZ[rate_index], params, acc_min_g=regs[REG["acc_min"]] * 2.0 ** -12)
    n = len(acc)
    grav, bias = np.empty((n, 3)), np.empty((n, 3))
    prev = None
    for i in range(n):
        c = i % COUNTER_MODULO if counters is None else counters[i]
        steps = 1 if prev is None else min((c - prev - 1) % COUNTER_MODULO + 1, 255)
        prev = c
        grav[i], bias[i], _ = f.step(acc[i], gyr[i], steps)
    gx, gy, gz = grav.T
    pitch = np.arctan2(-gx, np.hypot(gy, gz))
    roll = np.arctan2(gy, np.hypot(gx, gz))
    return pitch, roll, bias[:, 1], bias[:, 0], grav
