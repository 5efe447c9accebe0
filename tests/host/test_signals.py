"""Signals sent to real processes at random moments (docs/cli.md, *Signals*).

`host record --port` reads a pseudo-terminal (pyserial opens the slave) while the test
streams frames into the master; `host record --sim` runs the firmware model; `host view`
serves a page that a WebSocket client keeps open while it records. Each gets SIGINT or
SIGTERM at a random point, sometimes a second signal a few ms later, and must leave a
complete log: every byte sent before the stop in the .bin, the CSV with every good frame,
the metadata finished; exit status 0, no traceback. The random points come from a seeded
generator, so a failure names the seed that reproduces it.
"""
import asyncio
import json
import os
import random
import re
import signal
import subprocess
import sys
import threading
import time
import tty

import numpy as np
import pytest

from protocol.decode import decode_bytes
from protocol.wire import encode_frame

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SIGNALS = {"INT": signal.SIGINT, "TERM": signal.SIGTERM}


class Proc:
    """A `python -m host ...` process whose stderr is collected line by line."""

    def __init__(self, *args):
        self.p = subprocess.Popen([sys.executable, "-m", "host", *map(str, args)], cwd=ROOT,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                  env={**os.environ, "HOST_DEBUG": "", "PYTHONFAULTHANDLER": "1"})
        self.lines, self.first = [], threading.Event()
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self):
        for line in self.p.stderr:
            self.lines.append(line)
            self.first.set()
        self.first.set()

    def wait_for(self, pattern, timeout=60):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for ln in self.lines:
                m = re.search(pattern, ln)
                if m:
                    return m
            if self.p.poll() is not None:
                break
            time.sleep(0.01)
        raise AssertionError(f"no {pattern!r} on stderr: {''.join(self.lines)}")

    def signal(self, first, second=None, gap_s=0.0):
        self.p.send_signal(SIGNALS[first])
        if second:
            time.sleep(gap_s)
            if self.p.poll() is None:
                self.p.send_signal(SIGNALS[second])

    def finish(self, timeout=30):
        try:
            self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            # a hang: SIGABRT makes faulthandler print every thread's stack on stderr
            self.p.send_signal(signal.SIGABRT)
            self.p.wait(10)
            self._t.join(5)
            raise AssertionError(f"no exit within {timeout} s:\n{''.join(self.lines)}")
        finally:
            if self.p.poll() is None:
                self.p.kill()
                self.p.wait()
        self._t.join(5)
        return self.p.returncode, "".join(self.lines)


def assert_complete_log(path, sent=None):
    """The log's files agree: metadata finished, CSV = the good frames of the .bin."""
    raw = path.read_bytes()
    meta = json.loads(path.with_name(path.name + ".meta.json").read_text())
    if sent is not None:
        assert raw == sent, (len(raw), len(sent))
    dec = decode_bytes(raw)
    lines = path.with_suffix(".csv").read_text().splitlines()
    assert lines[0].startswith("counter,")
    assert len(lines) - 1 == dec.stats.frames
    if dec.stats.frames:
        counters = [int(ln.split(",", 1)[0]) for ln in lines[1:]]
        assert counters == dec.counter.tolist()
    return raw, meta, dec


def _interpreter_start_up(err):
    """CPython prints a KeyboardInterrupt traceback (or "Fatal Python error" while importing
    `site`) for a SIGINT that arrives while it is still starting up: a traceback none of
    whose frames is the project's, before `host/__main__.py` can install anything."""
    frames = re.findall(r'File "([^"]+)"', err)
    return ("KeyboardInterrupt" in err and bool(frames)
            and not any(f.startswith(ROOT) for f in frames))


class PtyFeeder:
    """A raw pseudo-terminal whose master a thread fills with `stream` in 64-byte chunks
    (~100 kB/s, as a fast link would) until `stop` is set; `written` counts what went in."""

    def __init__(self, stream):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.stream, self.written, self.stop = stream, 0, threading.Event()
        self.thread = threading.Thread(target=self._write)

    def _write(self):
        while not self.stop.is_set() and self.written < len(self.stream):
            try:
                self.written += os.write(self.master,
                                         self.stream[self.written:self.written + 64])
            except BlockingIOError:
                pass
            time.sleep(0.0005)

    def close(self):
        self.stop.set()
        os.close(self.master)
        os.close(self.slave)


def _plan(seed, n_signals_max=2):
    rng = random.Random(seed)
    first = rng.choice(["INT", "TERM"])
    second = rng.choice([None, "INT", "TERM"])
    return rng, first, second, rng.choice([0.002, 0.005, 0.025])


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_record_port_signals_at_random_points(tmp_path, seed):
    rng, first, second, gap = _plan(seed)
    pty = PtyFeeder(b"".join(encode_frame(i % 32768, [(i * 7 + k) % 1024 for k in range(6)])
                             for i in range(40000)) + b"\x00\x41")
    out = tmp_path / "rec.bin"
    proc = Proc("record", "--port", os.ttyname(pty.slave), "-o", out)
    try:
        proc.wait_for(r"\d+ B")     # the first progress line: the read loop runs
        pty.thread.start()
        time.sleep(rng.uniform(0.05, 0.8))
        pty.stop.set()
        pty.thread.join()
        proc.signal(first, second, gap)
        rc, err = proc.finish()
    finally:
        pty.close()
    where = f"seed {seed}: {first}+{second} {gap}s: rc {rc}\n{err}"
    assert rc == 0 and "Traceback" not in err, where
    raw, meta, dec = assert_complete_log(out, sent=pty.stream[:pty.written])
    assert pty.written > 0 and meta["bytes"] == len(raw) and "stopped" in meta, where


@pytest.mark.parametrize("seed", [5, 6])
def test_record_port_signal_at_any_moment_of_start_up(tmp_path, seed):
    """Before the log exists a signal ends the command with one line and no files; after,
    the log is complete: no third outcome."""
    rng, first, second, gap = _plan(seed)
    master, slave = os.openpty()
    out = tmp_path / "rec.bin"
    proc = Proc("record", "--port", os.ttyname(slave), "-o", out, "-q")
    try:
        time.sleep(rng.uniform(0.1, 1.5))
        proc.signal(first, second, gap)
        rc, err = proc.finish()
    finally:
        os.close(master)
        os.close(slave)
    if _interpreter_start_up(err):      # the interpreter's own, before any project code ran
        assert rc in (1, -2, 130) and not list(tmp_path.iterdir()), err
        return
    assert "Traceback" not in err, err
    if out.exists():
        assert rc == 0, err
        assert_complete_log(out)
    else:
        assert rc == 130 and err.strip() == "host: error: interrupted", (rc, err)
        assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("seed", [7, 8])
def test_record_sim_keeps_what_was_sent(tmp_path, seed):
    rng, first, second, gap = _plan(seed)
    out = tmp_path / "sim.bin"
    proc = Proc("record", "--sim", "pitch-swing", "--seconds", "200", "-o", out)
    proc.wait_for("Ctrl-C stops and keeps")
    time.sleep(rng.uniform(0.3, 1.2))
    proc.signal(first, second, gap)
    rc, err = proc.finish(timeout=60)
    assert rc == 0 and "Traceback" not in err, err
    raw, meta, dec = assert_complete_log(out)
    assert 0 < meta["stopped_early_s"] < 200 and dec.stats.frames > 0
    assert dec.stats.bad_frames == 0 and dec.stats.missing == 0
    with np.load(out.with_name("sim.bin.truth.npz")) as z:
        assert dec.stats.frames <= len(z["t"]) <= dec.stats.frames + 1


async def _view_session(port, seconds, plan_signal):
    import aiohttp
    async with aiohttp.ClientSession() as s:
        async with s.ws_connect(f"http://127.0.0.1:{port}/ws") as ws:
            await ws.send_str(json.dumps({"t": "record", "on": True, "name": "v"}))
            t_end = time.monotonic() + seconds
            frames = 0
            while time.monotonic() < t_end:
                try:
                    m = await asyncio.wait_for(ws.receive(), 0.1)
                except asyncio.TimeoutError:
                    continue
                if m.type == aiohttp.WSMsgType.TEXT and m.data.startswith('{"t":"frames"'):
                    frames += 1
            t_sig = time.monotonic()
            plan_signal()
            closed = None
            while closed is None and time.monotonic() - t_sig < 5:     # the page's side
                m = await ws.receive()
                if m.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED,
                              aiohttp.WSMsgType.CLOSING):
                    closed = time.monotonic() - t_sig
            return frames, closed, t_sig


@pytest.mark.parametrize("seed", [9])
def test_view_stops_acquisition_recording_and_pages_within_a_second(tmp_path, seed):
    rng, first, second, gap = _plan(seed)
    proc = Proc("view", "--sim", "pitch-swing", "--start", "--http-port", "0",
                "--log-dir", tmp_path)
    port = int(proc.wait_for(r"http://127\.0\.0\.1:(\d+)/").group(1))
    frames, closed, t_sig = asyncio.run(_view_session(
        port, rng.uniform(0.5, 1.5), lambda: proc.signal(first, second, gap)))
    rc, err = proc.finish(timeout=20)
    exit_s = time.monotonic() - t_sig        # an upper bound: includes the test's own wait
    where = f"seed {seed}: {first}+{second} {gap}s: rc {rc}\n{err}"
    assert rc == 0 and "Traceback" not in err, where
    assert frames > 0 and closed is not None and closed < 1.0, (frames, closed, where)
    assert exit_s < 1.0, (exit_s, where)      # measured 0.06-0.1 s here
    raw, meta, dec = assert_complete_log_view(tmp_path / "v.bin")
    assert meta["bytes"] == len(raw) > 0 and "stopped" in meta and dec.stats.frames > 0, where


def assert_complete_log_view(path):
    """The viewer writes no CSV: the .bin and its finished metadata."""
    raw = path.read_bytes()
    meta = json.loads(path.with_name(path.name + ".meta.json").read_text())
    return raw, meta, decode_bytes(raw)


@pytest.mark.parametrize("seed", [11])
def test_view_on_a_serial_port_records_every_byte_until_the_stop(tmp_path, seed):
    rng, first, second, gap = _plan(seed)
    pty = PtyFeeder(b"".join(encode_frame(i % 32768, [(i * 5 + k) % 1024 for k in range(6)])
                             for i in range(20000)))
    proc = Proc("view", "--port", os.ttyname(pty.slave), "--http-port", "0", "--log-dir",
                tmp_path)

    async def session(port):
        import aiohttp
        async with aiohttp.ClientSession() as s:
            async with s.ws_connect(f"http://127.0.0.1:{port}/ws") as ws:
                await ws.send_str(json.dumps({"t": "record", "on": True, "name": "p"}))
                while True:                       # recording before the first byte is sent
                    m = await asyncio.wait_for(ws.receive(), 10)
                    if m.type == aiohttp.WSMsgType.TEXT and "recording to" in m.data:
                        break
                pty.thread.start()
                await asyncio.sleep(rng.uniform(0.3, 1.0))
                pty.stop.set()
                pty.thread.join()
                t_sig = time.monotonic()
                proc.signal(first, second, gap)
                while True:
                    m = await ws.receive()
                    if m.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED,
                                  aiohttp.WSMsgType.CLOSING):
                        return time.monotonic() - t_sig
    try:
        port = int(proc.wait_for(r"http://127\.0\.0\.1:(\d+)/").group(1))
        closed = asyncio.run(session(port))
        rc, err = proc.finish(timeout=20)
    finally:
        pty.close()
    where = f"seed {seed}: {first}+{second} {gap}s: rc {rc}\n{err}"
    assert rc == 0 and "Traceback" not in err and closed < 1.0, where
    raw, meta, dec = assert_complete_log_view(tmp_path / "p.bin")
    assert raw == pty.stream[:pty.written] and meta["bytes"] == len(raw) and "stopped" in meta, where
