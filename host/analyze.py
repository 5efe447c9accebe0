"""Offline analysis of a decoded log: the thesis's figures 20-29 and a text summary.

Figure files (PNG, matplotlib Agg), after the thesis's section 3.4:

    fig20_acceleration.png     raw accelerometer counts and acceleration in m/s^2
    fig21_pitch_geometry.png   pitch from gravity: the geometry, and a_x/g against the
                               accelerometer pitch with the sine law it follows
    fig22_accel_pitch.png      pitch (and roll) from the accelerometer alone
    fig23_gyro_rate.png        raw pitch-gyro counts and angular rate in deg/s
    fig24_gyro_angle.png       angular rate and the integrated pitch angle (drifts)
    fig25_pitch_kalman_seed.png   pitch without filter (integrated gyro) and with the
                                  thesis's Kalman filter ("seed")
    fig26_pitch_kalman_tkj.png    the same with the TKJ variant ("tkj")
    fig27_pitch_kalman_default.png  the same with the default estimator
    fig28_pitch_compare.png    pitch from every estimator, plus ground truth (truth sidecar)
                               and the FPGA's own Kalman (attitude frames) when present
    fig29_roll_kalman.png      roll without and with the Kalman filters

The thesis's figures 26-28 repeat figure 25 at other sample rates from other captures; one
log has one rate, so here they compare the estimators on the same data instead.
Angles come from host.attitude (imported when needed).
"""
import math
import os

import numpy as np

from protocol.attitude import ANGLE_LSB_RAD, PROGRAMS, program_of
from protocol.outputs import replace_atomically
from protocol.wire import BODY_GYRO, CHANNELS, COUNTER_MODULO

__all__ = ["FIGURES", "Analysis", "analyze", "unwrap_counter", "format_summary"]

FIGURES = ("fig20_acceleration", "fig21_pitch_geometry", "fig22_accel_pitch", "fig23_gyro_rate",
           "fig24_gyro_angle", "fig25_pitch_kalman_seed", "fig26_pitch_kalman_tkj",
           "fig27_pitch_kalman_default", "fig28_pitch_compare", "fig29_roll_kalman")
_PITCH_GYRO = BODY_GYRO[1][0]      # wire channel of the body-y (pitch) rate
_DEG = 180.0 / math.pi


def unwrap_counter(counter):
    """Monotonic sample index from a counter that wraps at COUNTER_MODULO (first = 0)."""
    c = np.asarray(counter, dtype=np.int64)
    if len(c) == 0:
        return c
    steps = np.diff(c) % COUNTER_MODULO
    return np.concatenate(([0], np.cumsum(steps)))


def _pitch_roll(x):
    """(pitch, roll) arrays from host.attitude results, whatever their container."""
    if hasattr(x, "pitch") and hasattr(x, "roll"):
        return np.asarray(x.pitch), np.asarray(x.roll)
    if isinstance(x, tuple) and len(x) == 2:
        return np.asarray(x[0]), np.asarray(x[1])
    a = np.asarray(x)
    if a.ndim == 2 and a.shape[1] == 2:
        return a[:, 0], a[:, 1]
    if a.ndim == 2 and a.shape[1] == 3:     # angles about body x, y, z: roll, pitch, yaw
        return a[:, 1], a[:, 0]
    raise TypeError(f"cannot read pitch and roll from {type(x).__name__}")


class Analysis:
    """Everything `analyze` computes; plots and summary read from it."""

    def __init__(self, decoded, calibration, rate_hz, truth=None, methods=("seed", "tkj", None)):
        from host import attitude
        self.decoded, self.cal, self.rate_hz = decoded, calibration, float(rate_hz)
        self.n = len(decoded.counter)
        if self.n == 0:
            raise ValueError("the log holds no IMU frames")
        self.index = unwrap_counter(decoded.counter)
        self.t = self.index / self.rate_hz
        self.acc, self.gyr = calibration.to_si(decoded.samples)
        self.acc_pitch, self.acc_roll = _pitch_roll(attitude.accel_angles(self.acc))
        self.gyro_pitch, self.gyro_roll = _pitch_roll(attitude.integrate_gyro(self.gyr, self.rate_hz))
        self.est = {}
        self.default_source = ""
        for m in methods:
            r = self._default(attitude) if m is None else \
                attitude.estimate_tilt(self.acc, self.gyr, self.rate_hz, method=m)
            p, ro = _pitch_roll(r)
            g = getattr(r, "gravity", None)
            g = np.asarray(attitude.gravity_from_angles(p, ro) if g is None else g)
            self.est["default" if m is None else m] = (p, ro, g)
        self.truth = self._align_truth(truth) if truth is not None else None
        self.truth_unmatched = truth is not None and self.truth is None
        self.fpga = self._fpga()

    def _default(self, attitude):
        """The recorded log is whole, so the default is the smoother ("gkf-smooth"), with the
        noise terms of the calibration file, else of the log's own still stretch, else (and
        for the gyro drift a short stretch cannot show) the Atomic IMU's datasheet figures at
        the calibration's range: the log is an Atomic IMU log, so no preset is picked."""
        noise = getattr(self.cal, "noise", None)
        sensor = attitude.atomic_imu_noise(self.rate_hz, self.cal.sensitivity_g)
        opts = dict(noise=noise) if noise is not None else dict(noise="auto", sensor=sensor)
        r = attitude.estimate_tilt(self.acc, self.gyr, self.rate_hz, method="gkf-smooth", **opts)
        source = "calibration file" if noise is not None else r.noise_source
        self.default_source = f"gkf-smooth, noise terms from {source}"
        return r

    def _align_truth(self, truth):
        """Truth rows matching each decoded frame by unwrapped counter (None if none match)."""
        tc = np.asarray(truth["counter"], dtype=np.int64) % COUNTER_MODULO
        tidx = unwrap_counter(tc)
        first = np.flatnonzero(tc == int(self.decoded.counter[0]))
        if len(first) == 0:
            return None
        want = self.index + tidx[first[0]]
        k = np.searchsorted(tidx, want)
        ok = k < len(tidx)
        ok[ok] = tidx[k[ok]] == want[ok]
        if not ok.any():
            return None
        from host.attitude import angles_from_gravity
        g = np.asarray(truth["gravity"], float)[k[ok]]
        # pitch and roll of the true "up" in host.attitude's own definitions, so that the
        # comparison does not depend on the simulator's Euler convention
        pitch, roll = angles_from_gravity(g)
        return {"mask": ok, "pitch": pitch, "roll": roll, "gravity": g,
                "euler_pitch": np.asarray(truth["pitch"], float)[k[ok]],
                "euler_roll": np.asarray(truth["roll"], float)[k[ok]]}

    def _fpga(self):
        d = self.decoded
        if len(d.att_counter) == 0:
            return None
        k = np.searchsorted(d.offset, d.att_offset) - 1
        ok = (k >= 0) & (d.counter[np.maximum(k, 0)] == d.att_counter)
        if not ok.any():
            return None
        programs = sorted({program_of(int(v)) for v in np.unique(d.att_status[ok])})
        return {"t": self.t[k[ok]], "pitch": d.att_pitch[ok] * ANGLE_LSB_RAD,
                "roll": d.att_roll[ok] * ANGLE_LSB_RAD, "k": k[ok], "program": "+".join(programs)}

    def _host_gkf_like_fpga(self, program):
        """The host's gkf with the FPGA gkf program's parameters (docs/kalman.md)."""
        from gateware.kalman_gkf import GKF_PROGRAM_PARAMS
        from host import attitude
        table = GKF_PROGRAM_PARAMS[program]
        rate = min(table, key=lambda hz: abs(hz - self.rate_hz))
        r = attitude.estimate_tilt(self.acc, self.gyr, self.rate_hz, noise=None, **table[rate])
        return r.pitch, r.roll

    def truth_errors(self):
        """Per estimator: RMS inclination error (deg) and RMS pitch / roll error (deg)."""
        if self.truth is None:
            return {}
        tr, m, out = self.truth, self.truth["mask"], {}
        for name, (p, r, g) in self.est.items():
            gu = g[m] / np.linalg.norm(g[m], axis=1, keepdims=True)
            tu = tr["gravity"] / np.linalg.norm(tr["gravity"], axis=1, keepdims=True)
            incl = np.arccos(np.clip((gu * tu).sum(axis=1), -1, 1))
            out[name] = tuple(float(np.sqrt(np.mean(e ** 2))) * _DEG for e in
                              (incl, _wrap(p[m] - tr["pitch"]), _wrap(r[m] - tr["roll"])))
        return out

    def summary(self):
        st = self.decoded.stats
        s = {"frames": st.frames, "attitude_frames": st.attitude_frames, "bad_frames": st.bad_frames,
             "skipped_bytes": st.skipped_bytes, "missing": st.missing, "rate_hz": self.rate_hz,
             "sensitivity_g": self.cal.sensitivity_g, "duration_s": float(self.t[-1] + 1 / self.rate_hz),
             "ranges_deg": {}, "default_estimator": self.default_source}
        for name, (p, r) in [("accelerometer", (self.acc_pitch, self.acc_roll)),
                             ("gyro integral", (self.gyro_pitch, self.gyro_roll))] + \
                [(k, v[:2]) for k, v in self.est.items()]:
            s["ranges_deg"][name] = (float(np.min(p)) * _DEG, float(np.max(p)) * _DEG,
                                     float(np.min(r)) * _DEG, float(np.max(r)) * _DEG)
        from protocol.log import status_summary
        s["relay_status"] = status_summary(self.decoded)
        s["truth_rms_deg"] = self.truth_errors()
        s["truth_unmatched"] = self.truth_unmatched
        if self.fpga is not None:
            s["fpga_program"] = prog = self.fpga["program"]
            k = self.fpga["k"]
            if prog in ("gkf", "gkf-atomic"):
                p, r = self._host_gkf_like_fpga(prog)
            else:
                p, r, _ = self.est["seed"] if "seed" in self.est else next(iter(self.est.values()))
            if prog in PROGRAMS:
                s[f"fpga_vs_host_{prog}_rms_deg"] = tuple(
                    float(np.sqrt(np.mean(_wrap(a - b) ** 2))) * _DEG
                    for a, b in ((self.fpga["pitch"], p[k]), (self.fpga["roll"], r[k])))
        return s


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _status_lines(s):
    """The FPGA's counters (its last status frame) beside the host decoder's own."""
    rs = s.get("relay_status")
    if not rs:
        return []
    c, sat = rs["counters"], set(rs["saturated"])
    v = lambda n: f"{c[n]}{'+' if n in sat else ''}"     # noqa: E731 ('+': saturated)
    out = [f"relay status: {rs['frames']} frames, last seq {rs['seq']} at byte {rs['offset']} "
           f"(counters since the relay's reset; '+' = saturated)",
           "  link health             FPGA     host",
           f"  good IMU frames   {v('framer_good'):>10} {rs['imu_frames_before']:>8}   "
           f"(host: frames before that status frame)",
           f"  bad frames        {v('framer_bad'):>10} {s['bad_frames']:>8}",
           f"  missing frames    {v('framer_missing'):>10} {s['missing']:>8}",
           f"  IMU wire: framing errors {v('imu_framing_errors')}  breaks {v('imu_breaks')}  "
           f"overruns {v('imu_overruns')}  framer resyncs {v('framer_resyncs')}",
           f"  FIFO lost bytes {v('fifo_lost')}  PC line errors {v('pc_errors')}  "
           f"PC bytes lost {v('pc_lost')}  attitude sent {v('att_sent')} dropped {v('att_dropped')}"]
    return out


def format_summary(s, log_name=""):
    lines = [f"log {log_name}".rstrip(),
             f"frames {s['frames']}  attitude frames {s['attitude_frames']}  bad frames {s['bad_frames']}  "
             f"skipped bytes {s['skipped_bytes']}  missing counter values {s['missing']}",
             f"rate {s['rate_hz']:g} Hz  range {s['sensitivity_g']:g} g  duration {s['duration_s']:.2f} s",
             "angle ranges (deg)      pitch min    max    roll min    max"]
    lines[2:2] = _status_lines(s)
    if s.get("default_estimator"):
        lines.insert(-1, f"default estimator: {s['default_estimator']}")
    for name, (p0, p1, r0, r1) in s["ranges_deg"].items():
        lines.append(f"  {name:20s} {p0:9.1f} {p1:6.1f} {r0:10.1f} {r1:6.1f}")
    if s["truth_rms_deg"]:
        lines.append("error against truth, RMS (deg)   inclination   pitch    roll   "
                     "(pitch/roll of the true up vector)")
        for name, (i, p, r) in s["truth_rms_deg"].items():
            lines.append(f"  {name:30s} {i:9.3f} {p:8.3f} {r:7.3f}")
    if s.get("truth_unmatched"):
        lines.append("truth sidecar present, but none of its counters match the decoded frames")
    if s.get("fpga_program"):
        lines.append(f"FPGA Kalman program (attitude frames' status): {s['fpga_program']}")
    for prog in PROGRAMS:
        if f"fpga_vs_host_{prog}_rms_deg" in s:
            p, r = s[f"fpga_vs_host_{prog}_rms_deg"]
            what = "seed filter" if prog == "seed" else f"gkf (the {prog} program's parameters)"
            lines.append(f"FPGA Kalman vs host {what}, RMS (deg): pitch {p:.3f}  roll {r:.3f}")
    return "\n".join(lines)


# --- figures ------------------------------------------------------------------
def _fig(rows=1, title=""):
    from matplotlib.figure import Figure
    fig = Figure(figsize=(9, 3.2 * rows), dpi=100)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    fig.suptitle(title)
    return fig, axes


def _save(fig, outdir, name):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    FigureCanvasAgg(fig)
    fig.tight_layout()
    # a stop midway leaves no half PNG; the format is named since the temporary name is not .png
    return replace_atomically(os.path.join(outdir, name + ".png"),
                              lambda tmp: fig.savefig(tmp, format="png"))


def _kalman_fig(a, outdir, name, method, title):
    fig, (ax,) = _fig(1, title)
    ax.plot(a.t, a.acc_pitch * _DEG, color="0.8", lw=0.6, label="accelerometer")
    ax.plot(a.t, a.gyro_pitch * _DEG, lw=1, label="without filter (gyro integral)")
    ax.plot(a.t, a.est[method][0] * _DEG, lw=1.2, label=f"with Kalman ({method})")
    ax.set(xlabel="time (s)", ylabel="pitch (deg)")
    ax.legend(loc="best", fontsize=8)
    return _save(fig, outdir, name)


def make_figures(a, outdir):
    os.makedirs(outdir, exist_ok=True)
    paths, d = [], a.decoded
    raw = d.samples.astype(float)
    rate = f"f = {a.rate_hz:g} Hz"

    fig, (ax0, ax1) = _fig(2, f"Fig. 20: accelerometer data and acceleration, {rate}")
    for i in range(3):
        ax0.plot(a.t, raw[:, i], lw=0.7, label=CHANNELS[i])
    ax0.set(ylabel="raw (counts)")
    ax0.legend(fontsize=8)
    for i, lab in enumerate("xyz"):
        ax1.plot(a.t, a.acc[:, i], lw=0.7, label=f"body {lab}")
    ax1.set(xlabel="time (s)", ylabel="acceleration (m/s$^2$)")
    ax1.legend(fontsize=8)
    paths.append(_save(fig, outdir, FIGURES[0]))

    from matplotlib.figure import Figure
    fig = Figure(figsize=(9, 4), dpi=100)
    g0, g1 = fig.subplots(1, 2)
    fig.suptitle("Fig. 21: pitch from the accelerometer and gravity")
    th = math.radians(35)
    g0.arrow(0, 0, math.cos(th), math.sin(th), width=0.02, color="C0", length_includes_head=True)
    g0.arrow(0, 0, 0, -1, width=0.02, color="C3", length_includes_head=True)
    g0.text(1.02 * math.cos(th), 1.02 * math.sin(th), "sensor x axis", color="C0")
    g0.text(0.05, -1.0, "g", color="C3")
    from matplotlib.patches import Arc
    g0.add_patch(Arc((0, 0), 0.5, 0.5, theta1=-90, theta2=math.degrees(th), color="0.3"))
    g0.text(0.28, -0.12, r"$\theta$", fontsize=11)
    g0.text(-0.45, -1.15, "thesis: a = g cos θ,  pitch = 90° − θ = asin(a / g)\n"
            "board frame (right): a_x / |a| = −sin(pitch)", fontsize=8)
    g0.set(xlim=(-0.5, 1.6), ylim=(-1.2, 1.0), aspect="equal")
    g0.axis("off")
    norm = np.linalg.norm(a.acc, axis=1)
    ratio = np.clip(a.acc[:, 0] / np.where(norm > 0, norm, 1), -1, 1)
    g1.plot(a.acc_pitch * _DEG, ratio, ".", ms=1.5, alpha=0.4, label="log")
    pp = np.linspace(-90, 90, 181)
    g1.plot(pp, -np.sin(np.radians(pp)), "k", lw=1, label=r"$-\sin(\mathrm{pitch})$")
    g1.set(xlabel="accelerometer pitch (deg)", ylabel="$a_x / |a|$")
    g1.legend(fontsize=8)
    paths.append(_save(fig, outdir, FIGURES[1]))

    fig, (ax,) = _fig(1, f"Fig. 22: angle from the accelerometer, {rate}")
    ax.plot(a.t, a.acc_pitch * _DEG, lw=0.7, label="pitch")
    ax.plot(a.t, a.acc_roll * _DEG, lw=0.7, label="roll")
    ax.set(xlabel="time (s)", ylabel="angle (deg)")
    ax.legend(fontsize=8)
    paths.append(_save(fig, outdir, FIGURES[2]))

    fig, (ax0, ax1) = _fig(2, f"Fig. 23: pitch gyro data and angular rate, {rate}")
    ax0.plot(a.t, raw[:, _PITCH_GYRO], lw=0.7)
    ax0.set(ylabel=f"raw {CHANNELS[_PITCH_GYRO]} (counts)")
    ax1.plot(a.t, a.gyr[:, 1] * _DEG, lw=0.7)
    ax1.set(xlabel="time (s)", ylabel="rate (deg/s)")
    paths.append(_save(fig, outdir, FIGURES[3]))

    fig, (ax0, ax1) = _fig(2, f"Fig. 24: angular rate and integrated pitch, {rate}")
    ax0.plot(a.t, a.gyr[:, 1] * _DEG, lw=0.7)
    ax0.set(ylabel="rate (deg/s)")
    ax1.plot(a.t, a.gyro_pitch * _DEG, lw=0.9)
    ax1.set(xlabel="time (s)", ylabel="integrated pitch (deg)")
    paths.append(_save(fig, outdir, FIGURES[4]))

    for name, method, label in ((FIGURES[5], "seed", "Fig. 25: pitch without and with Kalman (thesis filter)"),
                                (FIGURES[6], "tkj", "Fig. 26: pitch without and with Kalman (TKJ variant)"),
                                (FIGURES[7], "default", "Fig. 27: pitch without and with Kalman (default estimator)")):
        paths.append(_kalman_fig(a, outdir, name, method, f"{label}, {rate}"))

    fig, (ax,) = _fig(1, f"Fig. 28: pitch from every estimator, {rate}")
    for m, (p, _, _) in a.est.items():
        ax.plot(a.t, p * _DEG, lw=0.9, label=m)
    if a.fpga is not None:
        ax.plot(a.fpga["t"], a.fpga["pitch"] * _DEG, "--", lw=0.9, label="FPGA Kalman")
    if a.truth is not None:
        ax.plot(a.t[a.truth["mask"]], a.truth["pitch"] * _DEG, "k:", lw=1, label="truth")
    ax.set(xlabel="time (s)", ylabel="pitch (deg)")
    ax.legend(fontsize=8)
    paths.append(_save(fig, outdir, FIGURES[8]))

    fig, (ax,) = _fig(1, f"Fig. 29: roll without and with Kalman, {rate}")
    ax.plot(a.t, a.acc_roll * _DEG, color="0.8", lw=0.6, label="accelerometer")
    ax.plot(a.t, a.gyro_roll * _DEG, lw=1, label="without filter (gyro integral)")
    for m in ("seed", "default"):
        if m in a.est:
            ax.plot(a.t, a.est[m][1] * _DEG, lw=1.1, label=f"with Kalman ({m})")
    if a.truth is not None:
        ax.plot(a.t[a.truth["mask"]], a.truth["roll"] * _DEG, "k:", lw=1, label="truth")
    ax.set(xlabel="time (s)", ylabel="roll (deg)")
    ax.legend(fontsize=8)
    paths.append(_save(fig, outdir, FIGURES[9]))
    return paths


def analyze(decoded, calibration, rate_hz, outdir, truth=None):
    """Compute, draw the figures into `outdir`; returns (figure paths, summary dict)."""
    a = Analysis(decoded, calibration, rate_hz, truth)
    return make_figures(a, outdir), a.summary()
