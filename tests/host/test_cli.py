"""`python -m host` end to end: analyze, calibrate, record from a pty, config, bad input."""
import json
import os
import signal
import subprocess
import sys
import threading
import time
import tty

import numpy as np
import pytest

from host.analyze import FIGURES
from host.calibration import Calibration
from host.cli import main
from protocol.wire import FRAME_LEN, config_byte_for, encode_frame

from tests.host.synth import ACC_BIAS, GYRO_BIAS, make_log

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def run_cli(*args, timeout=120, **kw):
    return subprocess.run([sys.executable, "-m", "host", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout, **kw)


def assert_one_line_error(r, code=None):
    assert r.returncode != 0 if code is None else r.returncode == code
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr and "error" in lines[0]


def angle_ranges(text):
    """{name: [pitch min, max, roll min, max]} from the summary's angle range table."""
    block = text.split("angle ranges (deg)")[1].split("\n")[1:]
    out = {}
    for ln in block:
        if not ln.startswith("  "):
            break
        out[ln[2:22].strip()] = [float(x) for x in ln[22:].split()]
    return out


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    make_log(d / "still.bin", seconds=3, still=True, seed=1)
    raw, counts = make_log(d / "swing.bin", seconds=6, attitude=True, damage=4, seed=2)
    return d, raw, counts


def test_calibrate_then_analyze_writes_figures_and_summary(logs, capsys):
    d, raw, counts = logs
    cal_file = d / "cal.json"
    assert main(["calibrate", str(d / "still.bin"), "-o", str(cal_file), "--flat"]) == 0
    cal = Calibration.load(cal_file)
    assert np.allclose(cal.acc_bias, ACC_BIAS, atol=0.3) and np.allclose(cal.gyro_bias, GYRO_BIAS, atol=0.3)
    assert cal.sensitivity_g == 2.0                 # from the log's metadata
    capsys.readouterr()

    out = d / "figs"
    assert main(["analyze", str(d / "swing.bin"), "-o", str(out), "--calibration", str(cal_file)]) == 0
    text = capsys.readouterr().out
    from protocol.decode import decode_bytes
    st = decode_bytes(raw).stats
    assert f"frames {st.frames}  attitude frames {st.attitude_frames}  bad frames {st.bad_frames}" in text
    assert "rate 200 Hz  range 2 g" in text and "error against truth" in text and "FPGA Kalman" in text
    rows = angle_ranges(text)
    assert set(rows) == {"accelerometer", "gyro integral", "seed", "tkj", "default"}
    pmin, pmax = rows["accelerometer"][:2]
    assert -64 < pmin < -56 and 56 < pmax < 64      # the synthetic swing is +-60 deg
    inclination_default = float(text.split("\n  default")[-1].split()[0])
    assert inclination_default < 2.0
    for name in FIGURES:
        p = out / f"{name}.png"
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 15_000, name
        import matplotlib.image
        img = matplotlib.image.imread(p)
        assert img.shape[0] > 200 and img.shape[1] > 600
        # not blank: many distinct colours and ink on a sizeable share of the pixels
        rgb = (img[..., :3] * 255).astype(np.uint32).reshape(-1, 3)
        colours = np.unique(rgb[:, 0] << 16 | rgb[:, 1] << 8 | rgb[:, 2])
        assert len(colours) > 50 and (rgb.min(axis=1) < 230).mean() > 0.02, name
        # data drawn: coloured (non-grey) pixels; axes, ticks and text alone give none
        assert ((rgb.max(axis=1) - rgb.min(axis=1)) > 60).mean() > 0.002, name


def test_record_from_pty_keeps_everything_on_sigint(tmp_path):
    master, slave = os.openpty()
    tty.setraw(slave)
    frames = [encode_frame(i, [i % 1024, 2, 3, 4, 5, 6]) for i in range(3000)]
    sent = b"".join(frames) + b"\x00\x41\x5a"      # trailing junk and a partial frame
    out = tmp_path / "rec.bin"
    proc = subprocess.Popen([sys.executable, "-m", "host", "record", "--port", os.ttyname(slave),
                             "-o", str(out), "--sensitivity", "4", "--rate", "250"],
                            cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        cfg = b""
        deadline = time.monotonic() + 30
        while not cfg and time.monotonic() < deadline:     # the record command configures first
            import select
            if select.select([master], [], [], 0.1)[0]:
                cfg = os.read(master, 16)
        assert cfg == bytes([config_byte_for(4.0, 250)])

        def writer():
            for i in range(0, len(sent), 997):
                os.write(master, sent[i:i + 997])
                time.sleep(0.002)
        th = threading.Thread(target=writer)
        th.start()
        th.join()
        while out.stat().st_size < len(sent) and time.monotonic() < deadline:
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        err = proc.communicate(timeout=30)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
        os.close(slave)
    assert proc.returncode == 0, err
    assert out.read_bytes() == sent
    meta = json.loads((tmp_path / "rec.bin.meta.json").read_text())
    assert meta["config_bytes"] == [config_byte_for(4.0, 250)] and meta["sensitivity_g"] == 4.0
    assert meta["rate_hz"] == 250 and meta["bytes"] == len(sent) and "stopped" in meta
    assert "measured_rate_hz" not in meta or meta["measured_rate_hz"] > 0
    table = np.genfromtxt(tmp_path / "rec.csv", delimiter=",", skip_header=1)
    assert table.shape[0] == 3000 and table[:, 0].tolist() == list(range(3000))
    assert "3000 frames" in err and "3 skipped B" in err and "Traceback" not in err


def test_record_in_process_with_seconds_and_interrupt(tmp_path, capsys):
    master, slave = os.openpty()
    tty.setraw(slave)
    sent = b"".join(encode_frame(i, [7] * 6) for i in range(200))
    out = tmp_path / "r.bin"

    def feed_then_interrupt():
        time.sleep(0.3)
        os.write(master, sent)
        t0 = time.monotonic()
        while (not out.exists() or out.stat().st_size < len(sent)) and time.monotonic() - t0 < 20:
            time.sleep(0.02)
        os.kill(os.getpid(), signal.SIGINT)     # the main thread is inside record
    th = threading.Thread(target=feed_then_interrupt)
    th.start()
    try:
        rc = main(["record", "--port", os.ttyname(slave), "-o", str(out), "--seconds", "60", "-q"])
    finally:
        th.join()
        os.close(master)
        os.close(slave)
    assert rc == 0 and out.read_bytes() == sent
    assert len((tmp_path / "r.csv").read_text().splitlines()) == 201


def test_record_port_vanishing_keeps_data_and_reports_one_line(tmp_path):
    master, slave = os.openpty()
    tty.setraw(slave)
    sent = b"".join(encode_frame(i, [9] * 6) for i in range(100))
    out = tmp_path / "u.bin"
    proc = subprocess.Popen([sys.executable, "-m", "host", "record", "--port", os.ttyname(slave),
                             "-o", str(out), "-q"], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    os.close(slave)
    try:
        t0 = time.monotonic()
        while not out.exists() and time.monotonic() - t0 < 30:
            time.sleep(0.05)
        time.sleep(0.3)
        os.write(master, sent)
        while out.stat().st_size < len(sent) and time.monotonic() - t0 < 30:
            time.sleep(0.05)
        os.close(master)                     # the "cable" goes away
        err = proc.communicate(timeout=30)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1
    lines = err.strip().splitlines()
    assert "Traceback" not in err and "recording stopped, everything received is kept" in lines[-1]
    assert out.read_bytes() == sent
    assert len((tmp_path / "u.csv").read_text().splitlines()) == 101


def test_record_measures_frame_rate_and_analyze_uses_it(tmp_path, capsys):
    master, slave = os.openpty()
    tty.setraw(slave)
    out = tmp_path / "m.bin"

    def paced():                                    # 100 frames/s for 1.5 s
        time.sleep(0.3)
        t0 = time.monotonic()
        for i in range(150):
            os.write(master, encode_frame(i, [512, 512, 760, 512, 512, 512]))
            time.sleep(max(0.0, t0 + (i + 1) / 100 - time.monotonic()))
    th = threading.Thread(target=paced)
    th.start()
    try:
        assert main(["record", "--port", os.ttyname(slave), "-o", str(out), "--seconds", "2.2", "-q"]) == 0
    finally:
        th.join()
        os.close(master)
        os.close(slave)
    meta = json.loads((tmp_path / "m.bin.meta.json").read_text())
    assert meta["rate_hz"] is None and 70 < meta["measured_rate_hz"] < 130
    capsys.readouterr()
    assert main(["analyze", str(out), "-o", str(tmp_path / "f")]) == 0
    assert "rate from frame arrival times while recording" in capsys.readouterr().out


def test_record_stops_after_seconds(tmp_path):
    master, slave = os.openpty()
    tty.setraw(slave)
    # bytes written before the port is opened are flushed by the open, as on real hardware
    th = threading.Timer(0.4, os.write, (master, encode_frame(1, [1] * 6) * 3))
    th.start()
    try:
        t0 = time.monotonic()
        assert main(["record", "--port", os.ttyname(slave), "-o", str(tmp_path / "s.bin"), "--seconds", "1.5", "-q"]) == 0
        assert time.monotonic() - t0 < 10
    finally:
        th.join()
        os.close(master)
        os.close(slave)
    assert (tmp_path / "s.bin").read_bytes() == encode_frame(1, [1] * 6) * 3


@pytest.mark.parametrize("args, expect", [
    (["--sensitivity", "2", "--rate", "200"], bytes([config_byte_for(2.0, 200)])),
    (["--sensitivity", "6", "--rate", "50", "--stock", "--run"], b"(),#"[:0] + b"(" + b")" + b"#"),
])
def test_config_sends_bytes_to_port(args, expect):
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        assert main(["config", "--port", os.ttyname(slave), *args]) == 0
        time.sleep(0.05)
        got = os.read(master, 64)
    finally:
        os.close(master)
        os.close(slave)
    assert got == expect


def test_bad_inputs_give_one_line_and_nonzero_exit(tmp_path, logs, capsys):
    d, _, _ = logs
    junk = tmp_path / "junk.bin"
    junk.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    bad_meta = tmp_path / "m.bin"
    bad_meta.write_bytes(encode_frame(0, [0] * 6))
    (tmp_path / "m.bin.meta.json").write_text("{nope")
    bare = tmp_path / "bare.bin"
    bare.write_bytes(encode_frame(0, [0] * 6) * 20)
    bad_cal = tmp_path / "bad_cal.json"
    bad_cal.write_text('{"format": "atomic-imu-calibration/1"}')
    cases = [
        (["analyze", tmp_path / "missing.bin"], 1, "cannot read"),
        (["analyze", junk], 1, "no IMU frames"),
        (["analyze", bad_meta], 1, "JSON"),
        (["analyze", bare], 1, "--rate"),
        (["analyze", d / "swing.bin", "--calibration", bad_cal], 1, "lacks"),
        (["analyze", d / "swing.bin", "--rate", "-3"], 2, "> 0"),
        (["calibrate", d / "swing.bin"], 2, "required"),
        (["calibrate", bare, "-o", tmp_path / "c.json"], 1, "sits at the end of the ADC"),
        (["record", "--port", tmp_path / "no-such-tty", "-o", tmp_path / "x.bin"], 1, "cannot open"),
        (["record", "--port", "loop://", "--sim", "x", "-o", tmp_path / "x.bin"], 2, "not allowed"),
        (["config", "--port", "loop://", "--sensitivity", "2", "--rate", "150"], 1, "no configuration byte"),
        (["config", "--port", "loop://", "--sensitivity", "5", "--rate", "100"], 2, "not one of"),
        (["frobnicate"], 2, "invalid choice"),
    ]
    for args, code, text in cases:             # in-process: an escaping exception fails the test
        capsys.readouterr()
        try:
            rc = main([str(a) for a in args])
        except SystemExit as e:                 # argparse
            rc = e.code
        err = capsys.readouterr().err
        assert rc == code, (args, err)
        assert len(err.strip().splitlines()) == 1 and text in err, (args, err)
    assert not (tmp_path / "x.bin").exists()      # a failed open leaves no empty log behind
    # and as real processes: exit status and stderr exactly as a user sees them
    for args, code, text in (cases[1], cases[5]):
        r = run_cli(*args)
        assert_one_line_error(r, code)
        assert text in r.stderr


def test_record_sim_calibrate_analyze_end_to_end(tmp_path):
    """Simulated unit (firmware + sensor models): static capture -> calibration -> swing."""
    r = run_cli("record", "--sim", "static", "--seconds", "2", "--rate", "250", "--seed", "3",
                "-o", tmp_path / "still.bin")
    assert r.returncode == 0, r.stderr
    assert "500 frames" in r.stderr or "501 frames" in r.stderr
    r = run_cli("calibrate", tmp_path / "still.bin", "--flat", "-o", tmp_path / "cal.json")
    assert r.returncode == 0, r.stderr
    r = run_cli("record", "--sim", "pitch-swing", "--seconds", "6", "--rate", "250", "--seed", "3",
                "-o", tmp_path / "swing.bin")
    assert r.returncode == 0, r.stderr
    meta = json.loads((tmp_path / "swing.bin.meta.json").read_text())
    assert meta["rate_hz"] == 250 and meta["config_bytes"] == [config_byte_for(1.5, 250)]
    assert (tmp_path / "swing.bin.truth.npz").exists() and (tmp_path / "swing.csv").exists()
    r = run_cli("analyze", tmp_path / "swing.bin", "--calibration", tmp_path / "cal.json",
                "-o", tmp_path / "figs")
    assert r.returncode == 0, r.stderr
    rows = angle_ranges(r.stdout)
    assert rows["accelerometer"][0] < -80 and rows["accelerometer"][1] > 80     # +-90 deg swing
    # calibrated, the thesis's filter follows the true vertical within a few degrees
    truth_rows = r.stdout.split("error against truth")[1].splitlines()
    seed_incl = float(next(ln for ln in truth_rows if ln.split()[:1] == ["seed"]).split()[1])
    assert seed_incl < 3.0, r.stdout
    assert all((tmp_path / "figs" / f"{n}.png").read_bytes()[:8] == PNG_MAGIC for n in FIGURES)


def test_record_sim_bad_motion_or_rate(tmp_path):
    r = run_cli("record", "--sim", "loop-the-loop", "-o", tmp_path / "x.bin")
    assert_one_line_error(r, 1)
    assert "unknown motion" in r.stderr and "pitch-swing" in r.stderr
    r = run_cli("record", "--sim", "static", "--rate", "150", "-o", tmp_path / "x.bin")
    assert_one_line_error(r, 1)
    assert "not 150" in r.stderr


@pytest.mark.verilator
def test_record_whole_board_on_verilator_then_analyze(tmp_path):
    """The whole board at 100 MHz, 1.5 s (about 5 s here since the Verilator library skips the
    cycles that change nothing; it was opt-in at ~2 minutes)."""
    r = run_cli("record", "--sim", "pitch-swing", "--seconds", "1.5", "--rate", "300",
                "--backend", "verilator", "-o", tmp_path / "b.bin", timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads((tmp_path / "b.bin.meta.json").read_text())["source"] == "sim.board/verilator"
    r = run_cli("analyze", tmp_path / "b.bin", "-o", tmp_path / "figs")
    assert r.returncode == 0, r.stderr
    assert "frames 330" in r.stdout or "frames 331" in r.stdout       # 1.1 s of streaming at 300 Hz
    assert all((tmp_path / "figs" / f"{n}.png").read_bytes()[:8] == PNG_MAGIC for n in FIGURES)
