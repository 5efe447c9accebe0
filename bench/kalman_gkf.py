"""Both datapath programs (seed, gkf), fixed point and float, on BROAD in Atomic IMU counts and
on simulated Atomic IMU runs, against ground truth; the host's gkf on the same counts.

    python -m bench.kalman_gkf [--data DIR] [--seconds S] [--sim-seconds S] [--write]

BROAD trials (D. Laidig, M. Caruso, A. Cereatti, T. Seel, "BROAD - A Benchmark for Robust
Inertial Orientation Estimation", Data 6(7), 2021, doi:10.3390/data6070072, CC BY 4.0) are
resampled to 300 Hz and converted to the unit's raw counts at 6 g (sim.broad_counts: the
unit's scales, 10-bit rounding, saturation). Each program then runs on those counts with the
calibration registers at reset (the unit's default scales, mid-scale zeros): the bit-exact
model (gateware.kalman_model) and its float transcription (sim.kalman_reference for seed,
sim.gkf_reference for gkf and gkf-atomic). The host's gkf (host.attitude) runs on the same
counts converted back to SI with each program's parameters (rest detection on: the host's
whole filter) and as estimate_tilt's default for this unit (sensor="atomic-imu"). Errors:
inclination (angle between estimated and true "up"), RMS over BROAD's `movement` samples with
a valid optical reference; the seed program's "up" is rebuilt from its pitch and roll (all it
has; it cannot represent the sensor upside down), the gkf programs' is their gravity estimate
(the model's registers gx, gy, gz; the attitude frame carries its pitch and roll); model -
float: RMS of the pitch and roll differences over all samples. --write
replaces the "Datapath programs on BROAD in counts" section of docs/BENCHMARKS.md.
"""
import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from bench.broad import ATTRIBUTION, default_data_dir, load, write_section
from gateware.kalman_gkf import GKF, GKF_ATOMIC, GKF_PROGRAM_PARAMS
from gateware.kalman_model import KalmanModel
from gateware.kalman_program import SEED
from host.attitude import estimate_tilt, gravity_from_angles, inclination_error, up_from_quaternion
from protocol import RATES_HZ, STANDARD_GRAVITY
from protocol.attitude import ANGLE_LSB_RAD
from sim.broad_counts import broad_counts
from sim.gkf_reference import counts_to_si, gkf_float
from sim.kalman_reference import float_reference

SECTION = "## Datapath programs on BROAD in counts"


def run_model(program, raw, rate_index, sens):
    """(pitch, roll, gravity or None): gkf's gravity estimate is its registers gx, gy, gz."""
    m = KalmanModel(rate_index, sens, program=program)
    res, grav = [], []
    for i, row in enumerate(raw.tolist()):
        res.append(m.step(i & 0x7FFF, row))
        if program is not SEED:
            grav.append((m.r["gx"], m.r["gy"], m.r["gz"]))
    res = np.array(res)
    g = np.array(grav, float) if grav else None
    return res[:, 1] * ANGLE_LSB_RAD, res[:, 2] * ANGLE_LSB_RAD, g


def rms_deg(a, b):
    e = (np.degrees(a - b) + 180) % 360 - 180
    return float(np.sqrt(np.mean(e * e)))


def evaluate(raw, up, mask, rate_index, sens):
    """{row: (error vs truth deg, model - float RMS deg or None)}."""
    out = {}
    rate = RATES_HZ[rate_index]

    def score(g):
        return float(np.degrees(inclination_error(g, up, mask)))

    def angles(p, r):
        return score(gravity_from_angles(p, r))

    mp, mr, _ = run_model(SEED, raw, rate_index, sens)
    fp, fr = float_reference(raw, rate_index, sens)[:2]
    out["seed fixed point (model = gateware)"] = (angles(mp, mr), max(rms_deg(mp, fp), rms_deg(mr, fr)))
    out["seed float (sim.kalman_reference)"] = (angles(fp, fr), None)
    acc_g, gyr = counts_to_si(raw, sens)
    acc = acc_g * STANDARD_GRAVITY
    for prog in (GKF, GKF_ATOMIC):
        params = GKF_PROGRAM_PARAMS[prog.name]
        mp, mr, mg = run_model(prog, raw, rate_index, sens)
        fp, fr, _, _, fg = gkf_float(raw, rate_index, sens, params=params)
        out[f"{prog.name} fixed point (model = gateware)"] = (
            score(mg), max(rms_deg(mp, fp), rms_deg(mr, fr)))
        out[f"{prog.name} float (sim.gkf_reference)"] = (score(fg), None)
        h = estimate_tilt(acc, gyr, rate, noise=None, **params[rate])
        out[f"host gkf with {prog.name}'s parameters (rest detection on)"] = (score(h.gravity), None)
    t = estimate_tilt(acc, gyr, rate)
    out["host default, estimate_tilt(acc, gyr, rate) (noise terms from the data, else GKF_PARAMS)"] = (
        score(t.gravity), None)
    t = estimate_tilt(acc, gyr, rate, sensor="atomic-imu")
    out["host default, sensor=\"atomic-imu\" (noise terms from the data, else the unit's)"] = (
        score(t.gravity), None)
    return out


def broad_rows(data_dir, seconds):
    files = sorted(Path(data_dir).glob("*.hdf5"))
    if not files:
        raise SystemExit(f"kalman_gkf: no *.hdf5 trials in {data_dir} (set --data or BROAD_DATA_DIR)")
    cols, info = {}, []
    for f in files:
        d = load(f)
        b = broad_counts(d["acc"], d["gyr"], up_from_quaternion(d["quat"]), d["movement"], d["rate"])
        n = len(b["raw"]) if seconds is None else min(len(b["raw"]), int(seconds * 300))
        raw, up, mv = b["raw"][:n], b["up"][:n], b["movement"][:n]
        info.append((f.stem, n, b["clipped"]))
        print(f"{f.stem}: {n} samples", file=sys.stderr)
        cols[f.stem.split("_")[0]] = evaluate(raw, up, mv, b["rate_index"], b["sensitivity_index"])
    return cols, info


def sim_rows(seconds):
    from bench.broad import SIM_MOTIONS
    from sim.motion import make_motion
    from sim.sensor import simulate
    cols = {}
    for name, kw in SIM_MOTIONS:
        r = simulate(make_motion(name, seconds=seconds, rate=300.0, seed=3, **kw), 1.5, seed=1)
        raw = np.asarray(r.counts, dtype=np.int64)
        up = r.truth["gravity_body"]
        mask = np.arange(len(raw)) >= 3000              # after the first 10 s
        print(f"sim {name}: {len(raw)} samples", file=sys.stderr)
        cols[name] = evaluate(raw, up, mask, 3, 0)
    return cols


def table(cols):
    names = list(cols)
    rows = list(next(iter(cols.values())))
    lines = ["| program / filter | " + " | ".join(names) + " | mean | model - float RMS, per column (deg) |",
             "|---" * (len(names) + 3) + "|"]
    for r in rows:
        e = [cols[c][r][0] for c in names]
        d = [cols[c][r][1] for c in names]
        dd = " / ".join(f"{v:.4f}" for v in d) if d[0] is not None else ""
        lines.append(f"| {r} | " + " | ".join(f"{v:.2f}" for v in e) + f" | **{np.mean(e):.2f}** | {dd} |")
    return lines


def markdown(bcols, info, scols, command, sim_seconds):
    lines = [f"Command: `{command}`", "",
             f"Machine: this 2-core sandbox, CPython {platform.python_version()}; load average "
             f"{os.getloadavg()[0]:.1f} when the table was made.", "", ATTRIBUTION, "",
             "BROAD in Atomic IMU counts (`sim.broad_counts.broad_counts`): each trial resampled "
             "from 285.7 Hz to 300 Hz (linear), converted to the unit's raw counts with its "
             "default scales at 6 g (10-bit rounding, saturation at 0 and 1023), calibration "
             "registers at reset. Samples and saturated samples per channel (ax ay az pitch "
             "roll yaw): " + "; ".join(f"{s} {n} ({' '.join(str(int(c)) for c in cl)})"
                                       for s, n, cl in info) + ".", "",
             "Inclination error against BROAD's optical reference (deg, RMS over `movement`; "
             "seed: \"up\" rebuilt from its pitch and roll, which cannot represent the sensor "
             "upside down (trial 02 is, a third of the time); gkf programs: their gravity "
             "estimate), and the fixed-point model's RMS difference from its float "
             "transcription on the same counts (pitch or roll, whichever is larger; per "
             "trial):", ""]
    lines += table(bcols)
    if scols:
        lines += ["", f"The project's simulated Atomic IMU (`sim.motion` + `sim.sensor`, 1.5 g, "
                      f"300 Hz, {sim_seconds:g} s, motion seed 3, unit seed 1: unit offsets, "
                      "gains and drifting gyro zeros that the reset calibration does not "
                      "remove; error after the first 10 s):", ""]
        lines += table(scols)
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=default_data_dir())
    ap.add_argument("--seconds", type=float, default=None,
                    help="only the first S seconds of each trial (default: all)")
    ap.add_argument("--sim-seconds", type=float, default=60.0,
                    help="length of the simulated runs (0: none; default 60)")
    ap.add_argument("--write", action="store_true", help="update docs/BENCHMARKS.md")
    a = ap.parse_args(argv)
    if a.seconds is not None and not a.seconds > 0:
        ap.error("--seconds must be > 0")
    if a.sim_seconds < 0 or 0 < a.sim_seconds <= 10:
        ap.error("--sim-seconds must be 0 or more than 10 (the first 10 s are not scored)")
    bcols, info = broad_rows(a.data, a.seconds)
    scols = sim_rows(a.sim_seconds) if a.sim_seconds else {}
    cmd = ("python -m bench.kalman_gkf" + (f" --seconds {a.seconds:g}" if a.seconds else "")
           + (f" --sim-seconds {a.sim_seconds:g}" if a.sim_seconds != 60 else "") + " --write")
    text = markdown(bcols, info, scols, cmd, a.sim_seconds)
    print(text)
    if a.write:
        write_section(text, SECTION)
    return 0


if __name__ == "__main__":
    sys.exit(main())
