"""Tilt estimation on BROAD: inclination error and runtime per trial and method.

    .venv/bin/python -m bench.broad [--data DIR] [--repeat R] [--write]

Data: the BROAD trials in DIR (default: $BROAD_DATA_DIR, else <repo>/../shared/data/broad).
BROAD: D. Laidig, M. Caruso, A. Cereatti, T. Seel, "BROAD - A Benchmark for Robust Inertial
Orientation Estimation", Data 6(7), 2021, doi:10.3390/data6070072, licensed CC BY 4.0.

Inclination error: angle between the estimated and the true "up" in the sensor frame (true up
= R(opt_quat)^T e_z, opt_quat being the aligned optical sensor orientation in ENU), RMS over
the `movement` samples with a valid optical quaternion. Runtime: wall time of one call over
the whole trial, best of R (slow Python anchors run once). Numba kernels are compiled (or
loaded from cache) before timing; compile times are measured in fresh processes with an
empty cache. --write replaces the "Tilt estimation on BROAD" section of docs/BENCHMARKS.md.
"""
import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent

from host.attitude import GkfTilt, SeedTilt, estimate_tilt, inclination_error, up_from_quaternion

SECTION = "## Tilt estimation on BROAD"
ATTRIBUTION = ("Data: BROAD (D. Laidig, M. Caruso, A. Cereatti, T. Seel, \"BROAD - A Benchmark "
               "for Robust Inertial Orientation Estimation\", Data 6(7), 2021, "
               "doi:10.3390/data6070072), licensed CC BY 4.0; four trials as shipped in "
               "../shared/data/broad. The error figures below are derived from it.")


def default_data_dir():
    env = os.environ.get("BROAD_DATA_DIR")
    return Path(env) if env else REPO.parent / "shared" / "data" / "broad"


def load(path):
    import h5py
    with h5py.File(path, "r") as h:
        return dict(acc=np.ascontiguousarray(h["imu_acc"][:], dtype=np.float64),
                    gyr=np.ascontiguousarray(h["imu_gyr"][:], dtype=np.float64),
                    quat=h["opt_quat"][:], movement=h["movement"][:].astype(bool),
                    rate=float(h.attrs["sampling_rate"]))


# --- methods: each returns up vectors (N, 3) in the sensor frame ---------------------------
def ours(method, **options):
    return lambda d: estimate_tilt(d["acc"], d["gyr"], d["rate"], method=method, **options).gravity


def vqf_online(d):
    from vqf import VQF
    return up_from_quaternion(VQF(1.0 / d["rate"]).updateBatch(d["gyr"], d["acc"])["quat6D"])


def vqf_offline(d):
    from vqf import offlineVQF
    return up_from_quaternion(offlineVQF(d["gyr"], d["acc"], None, 1.0 / d["rate"])["quat6D"])


def fusion(d):
    import imufusion as F
    fs = d["rate"]
    ahrs = F.Ahrs()
    ahrs.set_settings(F.AhrsSettings(sample_rate=fs, convention=F.CONVENTION_ENU, gain=0.5,
                                     gyroscope_range=2000.0, acceleration_rejection=10.0,
                                     magnetic_rejection=0.0, rejection_timeout=5.0))
    offset = F.Bias()
    offset.set_settings(F.BiasSettings(sample_rate=fs, stationary_threshold=3.0,
                                       stationary_period=3.0))
    gyr_dps = np.degrees(d["gyr"])
    acc_g = d["acc"] / 9.80665
    q = np.empty((len(acc_g), 4))
    for i in range(len(acc_g)):
        ahrs.update_no_magnetometer(offset.update(gyr_dps[i]), acc_g[i])
        q[i] = ahrs.get_quaternion()
    return up_from_quaternion(q)


def madgwick(d):
    from ahrs.filters import Madgwick
    return up_from_quaternion(Madgwick(gyr=d["gyr"], acc=d["acc"], frequency=d["rate"]).Q)


METHODS = [  # (name, function, timing repeats allowed, description)
    ("seed", ours("seed"), True, "thesis per-axis Kalman (this repo)"),
    ("tkj", ours("tkj"), True, "TKJ variant (this repo)"),
    ("gkf", ours("gkf"), True, "default: gravity error-state Kalman (this repo)"),
    ("gkf preset=atomic", ours("gkf", preset="atomic"), True,
     "gkf with the Atomic IMU preset (for comparison only: tuned for drifting analog gyros)"),
    ("VQF 6D", vqf_online, True, "vqf.VQF.updateBatch, defaults, causal"),
    ("VQF 6D offline", vqf_offline, True, "vqf.offlineVQF, non-causal (forward-backward)"),
    ("Fusion", fusion, False, "imufusion 6D, gain 0.5, 2000 dps, rejection 10 deg, timeout 5, "
                              "gyro offset module (3 deg/s, 3 s); Python loop per sample"),
    ("Madgwick", madgwick, False, "ahrs.filters.Madgwick, default gain 0.033, 6D"),
]


def timed(fn, d, repeat):
    """(result, best wall time, best CPU time of this process) over `repeat` calls."""
    best, cpu, out = np.inf, np.inf, None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn(d)
        best = min(best, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return out, best, cpu


JIT_PROBE = """
import time, numpy as np
t0 = time.perf_counter()
from host.attitude import estimate_tilt
t1 = time.perf_counter()
acc = np.tile([0.0, 0.0, 9.81], (100, 1)); gyr = np.zeros((100, 3))
out = []
for m in ("seed", "tkj", "gkf"):
    t = time.perf_counter(); estimate_tilt(acc, gyr, 100.0, method=m); out.append(time.perf_counter() - t)
print(t1 - t0, *out)
"""


def jit_times():
    """(cold, warm) first-call seconds per method: empty numba cache, then that cache reused."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=str(REPO))
        runs = []
        for _ in range(2):
            r = subprocess.run([sys.executable, "-c", JIT_PROBE], env=env, capture_output=True,
                               text=True, check=True, cwd=str(REPO))
            runs.append([float(v) for v in r.stdout.split()])
    return runs


def streaming_rates(d, n=20000, chunk=100):
    """samples/s of the live forms: SeedTilt.update, GkfTilt.update, GkfTilt.update_many."""
    acc, gyr = d["acc"][:n].tolist(), d["gyr"][:n].tolist()
    out = []
    for f in (SeedTilt(d["rate"]), GkfTilt(d["rate"])):
        f.update(acc[0], gyr[0])
        t0 = time.perf_counter()
        for a, g in zip(acc, gyr):
            f.update(a, g)
        out.append(n / (time.perf_counter() - t0))
    f = GkfTilt(d["rate"])
    t0 = time.perf_counter()
    for i in range(0, n, chunk):
        f.update_many(d["acc"][i:i + chunk], d["gyr"][i:i + chunk])
    out.append(n / (time.perf_counter() - t0))
    return out


SIM_MOTIONS = (("combined", dict(amplitude=60.0, period=4.0)), ("pitch-swing", dict(amplitude=80.0)),
               ("vibration", dict(amplitude=0.5)))


def sim_trial(name, kw, seconds=120.0, rate=250.0, motion_seed=3, unit_seed=1):
    """An Atomic IMU run of the project's sensor model (sim.sensor), converted to SI with the
    unit's own zero-g, gains and gyro zero at t = 0 (an ideal calibration; the zeros then
    drift as the model has them). -> (acc, gyr, true up)."""
    from protocol import (ACC_V_PER_G, ADC_COUNTS, BODY_ACC, BODY_GYRO, GYRO_V_PER_DPS,
                          STANDARD_GRAVITY, VREF)
    from sim.motion import make_motion
    from sim.sensor import simulate
    r = simulate(make_motion(name, seconds=seconds, rate=rate, seed=motion_seed, **kw), 1.5,
                 seed=unit_seed)
    u, v = r.unit, (r.counts + 0.5) * VREF / ADC_COUNTS
    acc = np.stack([sg * (v[:, ch] - u.acc_zero_v[ch]) / (u.acc_gain[ch] * ACC_V_PER_G[1.5])
                    for ch, sg in BODY_ACC], 1) * STANDARD_GRAVITY
    gyr = np.radians(np.stack([sg * (v[:, ch] - u.gyro_zero_v[ch - 3])
                               / (u.gyro_gain[ch - 3] * GYRO_V_PER_DPS) for ch, sg in BODY_GYRO], 1))
    return np.ascontiguousarray(acc), np.ascontiguousarray(gyr), r.truth["gravity_body"]


def sim_table():
    """Inclination error (deg, after the first 10 s) on the Atomic IMU model, per motion."""
    methods = [("seed", dict(method="seed")), ("tkj", dict(method="tkj")), ("gkf", {}),
               ("gkf preset=atomic", dict(preset="atomic"))]
    rows = {m: [] for m, _ in methods + [("VQF 6D", None)]}
    for name, kw in SIM_MOTIONS:
        acc, gyr, up = sim_trial(name, kw)
        score = np.arange(len(up)) >= 2500
        for m, o in methods:
            g = estimate_tilt(acc, gyr, 250.0, **o).gravity
            rows[m].append(np.degrees(inclination_error(g, up, score)))
        g = vqf_online(dict(acc=acc, gyr=gyr, rate=250.0))
        rows["VQF 6D"].append(np.degrees(inclination_error(g, up, score)))
    names = [n for n, _ in SIM_MOTIONS]
    lines = ["| method | " + " | ".join(names) + " | mean |", "|---" * (len(names) + 2) + "|"]
    for m, e in rows.items():
        lines.append(f"| {m} | " + " | ".join(f"{v:.2f}" for v in e) + f" | {np.mean(e):.2f} |")
    return lines


def subsampled_lines(trials):
    """gkf and VQF 6D on every k-th sample (no anti-alias filter): other rates, same motion."""
    out = ["", "Other sample rates (every k-th sample of each trial, no anti-alias filtering; mean "
               "inclination error over the four trials, deg):", "",
           "| rate | gkf | VQF 6D |", "|---|---|---|"]
    for k in (1, 2, 3):
        e = {"gkf": [], "VQF 6D": []}
        for _, d in trials:
            dk = dict(acc=np.ascontiguousarray(d["acc"][::k]), gyr=np.ascontiguousarray(d["gyr"][::k]),
                      rate=d["rate"] / k)
            up = up_from_quaternion(d["quat"][::k])
            for name, fn in (("gkf", ours("gkf")), ("VQF 6D", vqf_online)):
                e[name].append(np.degrees(inclination_error(fn(dk), up, d["movement"][::k])))
        out.append(f"| {trials[0][1]['rate'] / k:.1f} Hz | {np.mean(e['gkf']):.3f} | "
                   f"{np.mean(e['VQF 6D']):.3f} |")
    return out


def run(data_dir, repeat):
    files = sorted(Path(data_dir).glob("*.hdf5"))
    if not files:
        raise SystemExit(f"broad: no *.hdf5 trials in {data_dir} (set --data or BROAD_DATA_DIR)")
    trials = [(f.stem, load(f)) for f in files]
    small = dict(acc=trials[0][1]["acc"][:500], gyr=trials[0][1]["gyr"][:500],
                 rate=trials[0][1]["rate"])
    for name, fn, fast, _ in METHODS[:3]:
        fn(small)   # compile / load the numba kernels before timing
    err = {m[0]: [] for m in METHODS}
    rt = {m[0]: [] for m in METHODS}
    cpu = {m[0]: [] for m in METHODS}
    for tname, d in trials:
        g_true = up_from_quaternion(d["quat"])
        for name, fn, fast, _ in METHODS:
            g, t, c = timed(fn, d, repeat if fast else 1)
            err[name].append(np.degrees(inclination_error(g, g_true, d["movement"])))
            rt[name].append(t)
            cpu[name].append(c)
            print(f"{tname} {name}: {err[name][-1]:.3f} deg, {t:.4f} s", file=sys.stderr)
    n = [len(d["acc"]) for _, d in trials]
    return trials, n, err, rt, cpu


def markdown(trials, n, err, rt, cpu, jit, stream_rate, command):
    names = [t for t, _ in trials]
    short = [t.split("_")[0] for t in names]
    lines = [f"Command: `{command}`", "",
             f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python "
             f"{platform.python_version()}, numba kernels (`@njit(cache=True)`); load average "
             f"{os.getloadavg()[0]:.1f} when the table was made (the machine is shared: runtimes "
             "vary by about 2x with load, the errors do not).", "",
             ATTRIBUTION, "",
             "Trials: " + ", ".join(f"{s} = {t} ({k} samples)" for s, t, k in zip(short, names, n))
             + f"; {trials[0][1]['rate']:.3f} Hz.", "",
             "Inclination error, RMS over `movement` (deg), and runtime of one call over the "
             "whole trial (s):", "",
             "| method | " + " | ".join(short) + " | mean error | " +
             " | ".join(f"t {s}" for s in short) + " | mean t |",
             "|---" * (2 * len(short) + 3) + "|"]
    for name, _, _, _ in METHODS:
        e, t = err[name], rt[name]
        lines.append(f"| {name} | " + " | ".join(f"{v:.3f}" for v in e) + f" | **{np.mean(e):.3f}** | "
                     + " | ".join(f"{v:.4f}" for v in t) + f" | {np.mean(t):.4f} |")
    g, v = np.mean(err["gkf"]), np.mean(err["VQF 6D"])
    worst = max(rt["gkf"])
    lines += ["", f"Targets: gkf mean error <= 1.0 deg: {'met' if g <= 1.0 else 'MISSED'} "
                  f"({g:.3f} deg); against causal VQF 6D ({v:.3f} deg): "
                  + (f"{g - v:+.3f} deg (behind)" if g > v else f"{g - v:+.3f} deg (ahead)")
                  + "; per-trial error: " + ", ".join(
                      f"{s} {'ahead' if a <= b else 'behind'}" for s, a, b in
                      zip(short, err["gkf"], err["VQF 6D"]))
                  + f". gkf runtime <= 0.05 s per trial: {'met' if worst <= 0.05 else 'MISSED'} "
                  f"(worst wall {worst:.4f} s, best of R; worst CPU time {max(cpu['gkf']):.4f} s)."]
    lines += ["", "Methods: " + "; ".join(f"**{m}**: {desc}" for m, _, _, desc in METHODS) + ".",
              "", "Filter speeds (samples/s, total samples of the four trials / total runtime):", ""]
    tot = sum(n)
    for name in ("seed", "tkj", "gkf", "VQF 6D"):
        lines.append(f"- {name}: {tot / sum(rt[name]) / 1e6:.1f} M samples/s wall "
                     f"({np.mean(rt[name]) * 1e3:.1f} ms per trial); CPU time of the process "
                     f"{np.mean(cpu[name]) * 1e3:.1f} ms per trial, worst {max(cpu[name]) * 1e3:.1f} ms "
                     f"({tot / sum(cpu[name]) / 1e6:.1f} M samples/s)")
    seed_one, gkf_one, gkf_chunk = stream_rate
    lines.append(f"- live forms: `SeedTilt.update` per sample {seed_one / 1e3:.0f} k samples/s; "
                 f"`GkfTilt.update` per sample {gkf_one / 1e3:.0f} k samples/s; "
                 f"`GkfTilt.update_many` in 100-sample chunks {gkf_chunk / 1e6:.2f} M samples/s")
    (imp_c, *cold), (imp_w, *warm) = jit
    lines += ["", "JIT compile (fresh process, empty numba cache; first call of each method on "
                  "100 samples, incl. the seed gain table): "
              + ", ".join(f"{m} {c:.2f} s" for m, c in zip(("seed", "tkj", "gkf"), cold))
              + f" (import {imp_c:.2f} s). First call in a later process (numba start-up, "
              "about 0.3 s, falls on whichever kernel runs first; then cache loads): "
              + ", ".join(f"{m} {w:.3f} s" for m, w in zip(("seed", "tkj", "gkf"), warm))
              + f" (import {imp_w:.2f} s). Runtimes above exclude compilation."]
    lines += subsampled_lines(trials)
    lines += ["", "Same filters on the project's own Atomic IMU model (`sim.motion` + `sim.sensor`: "
              "10-bit ADC, 1.5 g, LISY300AL gyros with a zero drifting ~0.3 deg/s/sqrt(s); 120 s "
              "at 250 Hz, motion seed 3, unit seed 1, ideal initial calibration; inclination error "
              "RMS after the first 10 s, deg). The default gkf parameters suit MEMS IMUs like "
              "BROAD's; for the Atomic IMU use `preset=\"atomic\"` (chosen on these simulated "
              "runs, checked on another motion/unit seed: docs/attitude.md). On BROAD that preset "
              f"gives {np.mean(err['gkf preset=atomic']):.2f} deg mean (table above): the presets "
              "are not interchangeable.", ""]
    lines += sim_table()
    return "\n".join(lines) + "\n"


def write_section(text, section=SECTION, path=REPO / "docs" / "BENCHMARKS.md"):
    """Replace the body of BENCHMARKS.md's `section` (up to the next "## "), appending the
    section when it is not there yet."""
    doc = path.read_text()
    if section not in doc:
        doc = doc.rstrip("\n") + "\n\n" + section + "\n"
    start = doc.index(section) + len(section)
    nxt = doc.find("\n## ", start)
    end = len(doc) if nxt < 0 else nxt + 1
    rest = "\n" + doc[end:] if nxt >= 0 else ""
    path.write_text(doc[:start] + "\n" + text + rest)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=default_data_dir())
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--write", action="store_true", help="update docs/BENCHMARKS.md")
    a = ap.parse_args(argv)
    if a.repeat < 1:
        ap.error("--repeat must be >= 1")
    trials, n, err, rt, cpu = run(a.data, a.repeat)
    text = markdown(trials, n, err, rt, cpu, jit_times(), streaming_rates(trials[0][1]),
                    ".venv/bin/python -m bench.broad" + (f" --repeat {a.repeat}" if a.repeat != 5 else "")
                    + " --write")
    print(text)
    if a.write:
        write_section(text)


if __name__ == "__main__":
    main()
