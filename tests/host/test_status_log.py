"""Status frames through `host record` (from a pty, as from a serial port) and `host analyze`:
NAME.status.csv row per frame, the last one in the metadata, the FPGA's counters beside the
host decoder's in the summary."""
import csv
import json
import os
import threading
import time
import tty

from host.cli import main
from protocol.status import STATUS_COUNTERS, STATUS_MAX, RelayStatus, encode_status
from protocol.wire import config_byte_for, encode_frame


def status(seq, good, **kw):
    c = dict.fromkeys(STATUS_COUNTERS, 0)
    c.update(framer_good=good, **kw)
    return RelayStatus(seq, c)


def test_record_writes_status_csv_and_meta_and_analyze_shows_both(tmp_path, capsys):
    master, slave = os.openpty()
    tty.setraw(slave)
    out = tmp_path / "s.bin"
    sent = []

    def feed():
        time.sleep(0.3)
        for i in range(300):
            os.write(master, encode_frame(i, [512, 512, 760, 512, 512, 512]))
            if i % 100 == 99:
                st = status(len(sent), i + 1, imu_framing_errors=2, fifo_lost=STATUS_MAX)
                sent.append(st)
                os.write(master, encode_status(st))
            if i % 50 == 0:
                time.sleep(0.01)
    th = threading.Thread(target=feed)
    th.start()
    try:
        assert main(["record", "--port", os.ttyname(slave), "-o", str(out), "--seconds", "1.2",
                     "-q", "--sensitivity", "1.5", "--rate", "200"]) == 0
    finally:
        th.join()
        os.close(master)
        os.close(slave)
    rows = list(csv.DictReader(open(tmp_path / "s.status.csv")))
    assert [int(r["seq"]) for r in rows] == [0, 1, 2]
    # frames written before the port was open are lost to the host, not to the relay: the
    # difference is the same for every row
    lost = 300 - sum(1 for _ in open(tmp_path / "s.csv")) + 1
    assert lost <= 2
    assert [int(r["framer_good"]) - lost for r in rows] == [int(r["imu_frames_before"]) for r in rows]
    assert [int(r["offset"]) for r in rows] == [(100 - lost) * 16, (200 - lost) * 16 + 33,
                                                (300 - lost) * 16 + 66]
    assert rows[0]["saturated"] == "fifo_lost" and rows[0]["fifo_lost"] == str(STATUS_MAX)
    meta = json.loads((tmp_path / "s.bin.meta.json").read_text())
    rs = meta["relay_status"]
    assert rs["frames"] == 3 and rs["seq"] == 2 and rs["counters"] == sent[-1].counters
    assert rs["imu_frames_before"] == 300 - lost and rs["saturated"] == ["fifo_lost"]
    assert meta["config_bytes"] == [config_byte_for(1.5, 200)]
    # analyze's summary (figures left out: they cost seconds and show no counter)
    from host.analyze import Analysis, format_summary
    from host.calibration import Calibration
    from protocol.decode import decode_bytes
    from protocol.log import read_log
    decoded = decode_bytes(read_log(out).raw)
    text = format_summary(Analysis(decoded, Calibration(), 200, methods=("seed",)).summary())
    assert "relay status: 3 frames, last seq 2" in text
    line = next(ln for ln in text.splitlines() if "good IMU frames" in ln).split()
    assert line[3:5] == ["300", str(300 - lost)]
    assert "FIFO lost bytes 65535+" in text


def test_record_asks_for_status_at_start_periodically_and_at_stop(tmp_path):
    """--status-request-s 0.4 on a port: a stand-in relay on the pty answers each request byte
    (0x05) with a status frame between its IMU frames; the log holds every answer, in order,
    and the metadata says how many were asked for."""
    master, slave = os.openpty()
    tty.setraw(slave)
    out = tmp_path / "q.bin"
    got, stop = bytearray(), threading.Event()

    def relay():
        i = answered = 0
        while not stop.is_set():
            time.sleep(0.005)
            try:
                import select
                while select.select([master], [], [], 0)[0]:
                    got.extend(os.read(master, 64))
            except OSError:
                return
            os.write(master, encode_frame(i & 0x7FFF, [512] * 6))
            i += 1
            while answered < got.count(0x05):
                os.write(master, encode_status(status(answered, i)))
                answered += 1
    th = threading.Thread(target=relay)
    th.start()
    try:
        assert main(["record", "--port", os.ttyname(slave), "-o", str(out), "--seconds", "1.0",
                     "-q", "--sensitivity", "1.5", "--rate", "200",
                     "--status-request-s", "0.4"]) == 0
        time.sleep(0.05)
    finally:
        stop.set()
        th.join()
        os.close(master)
        os.close(slave)
    # the configuration byte first, then the requests: start, 0.4 s, 0.8 s, stop
    assert bytes(got) == bytes((config_byte_for(1.5, 200),)) + b"\x05" * 4
    meta = json.loads((tmp_path / "q.bin.meta.json").read_text())
    assert meta["status_request_s"] == 0.4 and meta["status_requests"] == 4
    rows = list(csv.DictReader(open(tmp_path / "q.status.csv")))
    assert [int(r["seq"]) for r in rows] == [0, 1, 2, 3]       # the answer to the last one too
    assert meta["relay_status"]["frames"] == 4


def test_status_request_times_of_a_simulated_recording():
    from host.cli import sim_status_requests
    assert sim_status_requests(1.0, 0.3) == [0.01, 0.3, 0.6, 0.9, 0.98]
    assert sim_status_requests(1.0, 0) == [0.01, 0.98]
    assert sim_status_requests(0.02, 5) == [0.01, 0.015]
    assert sim_status_requests(0.004, 0) == [0.002, 0.003]
    fast = sim_status_requests(10, 1e-6)            # inside the range: one a millisecond
    assert 9900 < len(fast) <= 9971 and min(b - a for a, b in zip(fast, fast[1:])) >= 0.001 - 1e-9


def test_record_sim_sends_status_requests_to_the_simulated_relay(tmp_path):
    """record --sim on the Verilated board (the --kalman --status relay of
    tests/sim/test_telemetry.py, so the build is shared: status every 50 ms) with
    --status-request-s 0.11: requests at
    0.01, 0.11, 0.22, 0.33, 0.44 and 0.48 s, none within 10 ms of a periodic frame, so each
    adds exactly one status frame to the same run without them."""
    from gateware.config import RelayConfig
    from sim.backends import Scenario, run_backend
    out = tmp_path / "b.bin"
    relay = ["--clk-freq", "1843200", "--debounce-ms", "2", "--status", "--status-period-s", "0.05",
             "--kalman"]
    assert main(["record", "--sim", "pitch-swing", "--seconds", "0.5", "--rate", "300",
                 "--backend", "verilator", *relay, "--status-request-s", "0.11", "-q",
                 "-o", str(out)]) == 0
    meta = json.loads((tmp_path / "b.bin.meta.json").read_text())
    rows = list(csv.DictReader(open(tmp_path / "b.status.csv")))
    plain, _ = run_backend("verilator", Scenario(
        motion="pitch-swing", seconds=0.5, rate=300, sensitivity=1.5,
        relay=RelayConfig(clk_freq=1843200, debounce_ms=2, status=True, status_period_s=0.05,
                          kalman=True)))
    periodic = plain["telemetry"]["frames"]
    assert meta["status_requests"] == 6 and periodic >= 9
    assert [int(r["seq"]) for r in rows] == list(range(periodic + 6))
    assert meta["relay_status"]["frames"] == periodic + 6
    assert int(rows[-1]["framer_good"]) == int(rows[-1]["imu_frames_before"]) > 0
