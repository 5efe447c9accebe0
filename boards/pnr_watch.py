"""A board build script run under a watch on nextpnr's router.

nextpnr-ice40 0.4's router1 sometimes never converges on the relay with a Kalman datapath:
it re-routes the same arcs for ever with the remaining count constant (issue 12: the gkf build
sat at 1241 arcs for 500 000 iterations; the same netlist routes in 4 minutes with another
placement seed). router2 is no way out: it trips an assertion of this nextpnr on the same
netlist. So the build watches the router's progress lines in nextpnr's log and stops a run
whose remaining arcs have made no new low for STALL_ITERATIONS iterations; the caller retries
with another seed.
"""
import os
import re
import signal
import subprocess
import time

__all__ = ["STALL_ITERATIONS", "router_stalled", "run_watched"]

# a healthy route of this design takes 25 000 - 60 000 iterations in all; a stalled one
# repeats 1 000-iteration batches with the same remaining count
STALL_ITERATIONS = 150_000

# "Info:      25000 |     9903      14600 |  351   643 |       604|       0.43      10.41|"
_ROUTER_LINE = re.compile(r"^Info:\s+(\d+) \|\s+\d+\s+\d+ \|\s+\d+\s+\d+ \|\s+(\d+)\|", re.M)


def router_stalled(log_text, stall_iterations=STALL_ITERATIONS):
    """True when the router's remaining arcs made no new low in the last `stall_iterations`
    iterations of this log (one nextpnr run)."""
    best, best_at, last = None, 0, 0
    for it, remaining in _ROUTER_LINE.findall(log_text):
        it, remaining = int(it), int(remaining)
        if it < last:                   # a new routing pass restarts the count
            best, best_at = None, it
        last = it
        if best is None or remaining < best:
            best, best_at = remaining, it
    return best is not None and best > 0 and last - best_at >= stall_iterations


def run_watched(cmd, cwd, log_path, *, stall_iterations=STALL_ITERATIONS, poll_s=1.0, env=None):
    """Run `cmd` in `cwd` in its own process group; return its exit status, or None when it
    was stopped because the nextpnr log at `log_path` shows a stalled router. Ctrl-C stops
    the whole group before it propagates."""
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, start_new_session=True)
    try:
        while True:
            try:
                return proc.wait(timeout=poll_s)
            except subprocess.TimeoutExpired:
                pass
            try:
                text = log_path.read_text(errors="replace")
            except OSError:
                continue
            if router_stalled(text, stall_iterations):
                _stop(proc)
                return None
    except BaseException:
        _stop(proc)
        raise


def _stop(proc):
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                return
            time.sleep(0.05)
