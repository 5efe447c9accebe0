"""`python -m host`: record, analyze, calibrate, config, export (host/export.py), stream
(host/stream.py), view.

Every failure the user can cause (missing port, unreadable or wrong log, bad arguments) ends
with one line on stderr and a non-zero exit: 1 for errors, 2 for bad arguments (argparse),
130 when interrupted outside `record`. `record` treats Ctrl-C (SIGINT) and SIGTERM, once or
repeatedly, as "stop": it keeps and flushes everything received, writes the CSV, finishes
the metadata and exits 0. No command replaces a file it did not just make unless --force
(docs/cli.md, "Files each command writes"). Set HOST_DEBUG=1 to get tracebacks instead.
"""
import argparse
import datetime as _dt
import math
import os
import signal
import sys
import time

from protocol.wire import IMU_BAUD, RATE_KEYS, RATES_HZ, SENSITIVITIES_G
from gateware.config import ConfigError, RelayConfig

from protocol.argtypes import OneLineParser, bounded, positive, with_range

__all__ = ["main", "HostError"]


class HostError(Exception):
    """A failure reported to the user as one line."""


def _err(msg):
    print(f"host: error: {msg}", file=sys.stderr)


def _warn(msg):
    """A legal request that cannot do all it says: one line, and the command goes on."""
    print(f"host: warning: {msg}", file=sys.stderr, flush=True)


def _now():
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def _sensitivity(s):
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r} is not a number") from None
    if v not in SENSITIVITIES_G:
        raise argparse.ArgumentTypeError(f"{s} g is not one of {', '.join(map(str, SENSITIVITIES_G))}")
    return v


_sensitivity.range_text = "one of " + ", ".join(map(str, SENSITIVITIES_G))
_sensitivity.values, _sensitivity.kind = tuple(SENSITIVITIES_G), float


class _Progress:
    """Frame and error counters on stderr, at most every `interval` seconds."""

    def __init__(self, quiet, interval=0.5):
        self.quiet, self.interval, self.t0, self.last = quiet, interval, time.monotonic(), 0.0
        self.tty = sys.stderr.isatty()

    def line(self, nbytes, st):
        return (f"{time.monotonic() - self.t0:7.1f} s  {nbytes} B  {st.frames} frames  "
                f"{st.attitude_frames} attitude  {st.bad_frames} bad  {st.skipped_bytes} skipped B  "
                f"{st.missing} missing" + (f"  {st.status_frames} status" if st.status_frames else ""))

    def update(self, nbytes, st, force=False):
        now = time.monotonic()
        if self.quiet or (not force and now - self.last < self.interval):
            return
        self.last = now
        end = "\n" if force or not self.tty else ""
        print(("\r" if self.tty else "") + self.line(nbytes, st), end=end, file=sys.stderr, flush=True)


BAUD = bounded(int, 50, 12_000_000)         # what pyserial and USB adapters can be asked for
SEED = bounded(int, 0, 2**32 - 1)           # numpy's seed range
RECORD_SECONDS = positive(float, maximum=10_000_000)
STATUS_REQUEST_S = bounded(float, 0, 3600)    # 0: at the start and at the stop only
SIM_SECONDS_MAX = 3600.0                    # the firmware model keeps every byte in memory
SKIP = bounded(int, 0, 10**9)
ANALYZE_RATE = positive(float, maximum=100_000)
ACK_TIMEOUT = positive(float, maximum=60)


# Set by host/__main__.py: the process exits when the command returns, so the stop handlers
# stay (a signal between the command's end and the exit must not turn a finished recording
# into "interrupted"); in-process callers (tests) get their handlers back.
KEEP_STOP_HANDLERS = False


class _StopFlag:
    """SIGINT/SIGTERM set a flag instead of raising, so no write is cut in half; installed
    for the whole command, so a second signal during the final writes changes nothing."""

    def __init__(self):
        self.stop = False

    def __enter__(self):
        self.old = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self.old[sig] = signal.signal(sig, self._handler)
            except ValueError:      # not the main thread: keep the defaults
                pass
        return self

    def _handler(self, signum, frame):
        self.stop = True

    def __exit__(self, *exc):
        if KEEP_STOP_HANDLERS:      # the process ends next: a late signal changes nothing
            return
        for sig, h in self.old.items():
            signal.signal(sig, h)


# --- record -------------------------------------------------------------------
def _finish_log(path, calibration):
    """Decode the recorded file and write NAME.csv (and NAME.status.csv, with the last status
    frame in the metadata, when the relay sent any); returns the decoded log."""
    from protocol.decode import decode_bytes
    from protocol.log import (csv_path, read_log, status_csv_path, status_summary, update_meta,
                              write_csv, write_status_csv)
    log = read_log(path)
    decoded = decode_bytes(log.raw)
    write_csv(csv_path(path), decoded, calibration, _csv_times(decoded, log.meta, log.times))
    if decoded.status:
        write_status_csv(status_csv_path(path), decoded)
        update_meta(path, relay_status=status_summary(decoded))
    return decoded


def _csv_times(decoded, meta, records):
    """The CSV's time columns (protocol.timebase.FrameTimes), or None without a rate."""
    from protocol.timebase import frame_times
    try:
        return frame_times(decoded, meta, records)
    except ValueError:              # no rate in the metadata: configuration bytes, measured
        rate = _rate_for(meta, None)[0]
        return frame_times(decoded, meta, records, rate_hz=rate) if rate else None


def _calibration_for(meta, args_sensitivity=None, cal_path=None):
    from host.calibration import Calibration, ConfigTracker
    base = Calibration.load(cal_path) if cal_path else Calibration()
    tracked = ConfigTracker().feed(bytes((meta or {}).get("config_bytes", [])))
    sens = args_sensitivity or (meta or {}).get("sensitivity_g") or tracked.sensitivity_g
    return base.with_sensitivity(sens) if sens else base


def cmd_record(args):
    from protocol.log import check_new_log
    given = RelayConfig.given(args)
    if given and (args.sim is None or args.backend == "model"):
        raise ConfigError(f"{given[0]} sets the simulated relay: give --sim MOTION with "
                          f"--backend amaranth, icarus or verilator")
    if args.calibration:                # a wrong file fails now, not after the recording
        from host.calibration import Calibration
        Calibration.load(args.calibration)
    if args.status_request_s is not None and args.sim is not None and (
            args.backend == "model" or not args.status):
        raise ConfigError("--status-request-s asks the relay for status frames: with --sim give "
                          "--backend amaranth, icarus or verilator and --status")
    if args.sim is not None:
        return _record_sim(args)
    ignored = [o for o, v in (("--backend", args.backend != "model"), ("--seed", args.seed != 0))
               if v]
    if ignored:
        _warn(f"{' and '.join(ignored)} apply to --sim only; ignored with --port")
    if args.stock and args.sensitivity is None and args.rate is None:
        _warn("--stock without --sensitivity and --rate sends nothing")
    check_new_log(args.output, args.force)
    with _StopFlag() as flag:
        return _record_port(args, flag)


def _record_port(args, flag):
    from protocol.decode import StreamDecoder
    from protocol.log import LogWriter, csv_path, make_meta
    from host.calibration import ConfigTracker
    from host import serial_io
    config = b""
    if args.sensitivity is not None or args.rate is not None:
        if args.sensitivity is None or args.rate is None:
            raise HostError("give both --sensitivity and --rate to configure the IMU")
        config = serial_io.config_message(args.sensitivity, args.rate, stock=args.stock, run=args.stock)
    tracked = ConfigTracker().feed(config)
    every = args.status_request_s
    requests = _StatusRequests(every)
    port = serial_io.open_port(args.port, args.baud)
    dec, prog = StreamDecoder(), _Progress(args.quiet)
    writer = lost_port = None
    clock = []                      # (arrival time, frames so far): the measured frame rate
    try:
        meta = make_meta(f"serial:{args.port}", rate_hz=tracked.rate_hz,
                         sensitivity_g=tracked.sensitivity_g, config_bytes=config, baud=args.baud,
                         **({"status_request_s": every} if every is not None else {}))
        writer = LogWriter(args.output, meta, force=args.force)
        if config:
            serial_io.send(port, config)
        deadline = None if args.seconds is None else time.monotonic() + args.seconds
        try:
            requests.start(port)
            while not flag.stop and (deadline is None or time.monotonic() < deadline):
                requests.poll(port)
                data = serial_io.read_some(port)
                writer.write(data)
                if dec.feed(data):
                    clock.append((time.monotonic(), dec.stats.frames))
                prog.update(writer.bytes, dec.stats)
            requests.stop(port)         # the counters at the end, read in by the drain
            _drain(port, writer, dec)
        except serial_io.PortError as e:    # unplugged: keep what came, then report
            lost_port = e
    finally:
        port.close()
        if writer is not None:
            extra = {"stopped": _now(), "bytes": writer.bytes,
                     **({"status_requests": requests.sent} if every is not None else {})}
            if len(clock) >= 2 and clock[-1][0] - clock[0][0] > 0.5:
                extra["measured_rate_hz"] = round((clock[-1][1] - clock[0][1])
                                                  / (clock[-1][0] - clock[0][0]), 2)
            writer.close(**extra)
    dec.finish()
    prog.update(writer.bytes, dec.stats, force=True)
    _finish_log(args.output, _calibration_for(writer.meta, cal_path=args.calibration))
    print(f"wrote {args.output} ({writer.bytes} bytes), {csv_path(args.output)}", file=sys.stderr)
    if lost_port is not None:
        raise HostError(f"{lost_port}; recording stopped, everything received is kept")
    return 0


class _StatusRequests:
    """record --status-request-s: the status request byte (protocol.status.STATUS_REQUEST) at
    the start, every `every` seconds (0: never in between) and at the stop."""

    def __init__(self, every):
        self.every, self.sent, self.next = every, 0, None

    def _send(self, port):
        from host import serial_io
        from protocol.status import STATUS_REQUEST
        serial_io.send(port, bytes((STATUS_REQUEST,)))
        self.sent += 1

    def start(self, port):
        if self.every is not None:
            self._send(port)
            self.next = time.monotonic() + self.every if self.every else None

    def poll(self, port):
        if self.next is not None and time.monotonic() >= self.next:
            self._send(port)
            self.next = max(self.next + self.every, time.monotonic())  # no burst after a stall

    def stop(self, port):
        if self.every is not None:
            self._send(port)


def sim_status_requests(seconds, every, first=0.01, last_before=0.02):
    """Times of record --sim's status requests: at `first` s (the relay answers during the
    IMU's power-up too), every `every` s (0: none in between) and `last_before` s before the
    end (so that the answer is in the stream); closer together in a run too short for that.
    At most one a millisecond (a character takes 87 us at 115 200 baud; the relay answers all
    requests made while a status frame waits with that frame anyway)."""
    first = min(first, seconds / 2)
    end = max(first, seconds - min(last_before, seconds / 4))
    gap = min(0.001, seconds / 8)
    times = [first]
    if every:
        k = max(1, math.ceil(first / every))
        while k * every < end - gap:
            t = round(k * every, 9)
            if t >= times[-1] + gap:
                times.append(t)
            k = max(k + 1, math.ceil((t + gap) / every))
    if end >= times[-1] + gap:
        times.append(end)
    return times


RATE_CHOICES = sorted(set(RATES_HZ) | set(RATE_KEYS))
def _drain(port, writer, dec, quiet_s=0.05, max_s=0.5):
    """Keep what had arrived when the stop came: read until the port has been quiet for
    `quiet_s` (a pty or USB driver hands bytes over a little late), at most `max_s`."""
    t0 = last = time.monotonic()
    while time.monotonic() - last < quiet_s and time.monotonic() - t0 < max_s:
        try:
            waiting = port.in_waiting
            data = port.read(waiting) if waiting else b""
        except (OSError, TypeError, ValueError):    # the port went away: keep what we have
            return
        if data:
            writer.write(data)
            dec.feed(data)
            last = time.monotonic()
        else:
            time.sleep(0.005)


SIM_BACKENDS = ("model", "amaranth", "icarus", "verilator")


def _sim_run(motion, seconds, rate_hz, sensitivity_g, seed, backend, relay=None, flag=None,
             on_start=lambda: None, pc_send=()):
    """(raw PC bytes, meta, truth) of a simulated run; on the model, a stop set on `flag`
    ends it early with what the IMU had sent by then.

    backend "model": the firmware model (sim/imu_model.py) sampling the sensor model
    (sim/sensor.py), its byte stream taken as the PC stream. Without the --kalman build the
    relay forwards the IMU's bytes unchanged (sim.board reports the two streams identical),
    so this is the board's PC stream minus its timing, in a fraction of a second. The other
    backends run the whole board (sim.backends, as sim.board does; slow on "amaranth") with
    the relay `relay` (a gateware.config.RelayConfig; None: the default on that backend).
    """
    from protocol.log import make_meta
    try:
        from sim.motion import MOTIONS
    except ImportError:
        raise HostError("the simulator (sim/motion.py) is not available in this checkout") from None
    if motion not in MOTIONS:
        raise HostError(f"unknown motion {motion!r}; choose from {', '.join(sorted(MOTIONS))}")
    if backend == "model":
        try:
            from sim.imu_model import AtomicIMU
            from sim.backends import truth_for
            from sim.motion import make_motion
            from sim.sensor import SensorSource
        except ImportError as e:
            raise HostError(f"the firmware or sensor model is missing ({e})") from None
        from protocol.wire import config_byte_for
        cfg = config_byte_for(sensitivity_g, rate_hz)
        source = SensorSource(make_motion(motion, seconds=seconds + 0.1, seed=seed), seed=seed)
        imu = AtomicIMU(source, boot_s=0.0)
        imu.rx_byte(0.0, cfg)          # the thesis's byte starts the sampling
        t, step, extra = 0.0, 0.25, {}
        on_start()
        while t < seconds:
            if flag is not None and flag.stop:
                extra = {"stopped_early_s": round(t, 3)}
                break
            t = min(seconds, t + step)
            imu.advance(t)
        raw = bytes(b for _, b in imu.tx_log)
        truth = truth_for({"source": source, "imu": imu})
        meta = make_meta("sim.firmware-model", rate_hz=rate_hz, sensitivity_g=sensitivity_g,
                         config_bytes=[cfg], motion=motion, seconds=seconds, seed=seed, **extra)
        return raw, meta, truth
    try:
        from sim.backends import Scenario, default_clock, run_backend
    except ImportError as e:
        raise HostError(f"the simulated board (sim/backends.py) is not available ({e})") from None
    if relay is None:
        relay = RelayConfig(clk_freq=default_clock(backend))
    sc = Scenario(motion=motion, seconds=seconds, rate=rate_hz, sensitivity=sensitivity_g,
                  seed=seed, relay=relay, stop=flag, pc_send=pc_send)
    try:
        on_start()
        summary, truth = run_backend(backend, sc)
    except (ValueError, TypeError, RuntimeError) as e:
        raise HostError(f"simulated board: {e}") from None
    extra = ({"stopped_early_s": round(summary["stopped_early_s"], 3)}
             if "stopped_early_s" in summary else {})
    if pc_send:
        extra["status_requests"] = len(pc_send)
    meta = make_meta(f"sim.board/{backend}", rate_hz=rate_hz, sensitivity_g=sensitivity_g,
                     config_bytes=summary["config_bytes"], motion=motion, seconds=seconds, seed=seed,
                     **extra)
    return summary["pc_bytes"], meta, truth


def _record_sim(args):
    from protocol.log import check_new_log
    rate = args.rate if args.rate is not None else 200
    if rate not in RATES_HZ:
        raise HostError(f"the simulated board samples at {', '.join(map(str, RATES_HZ))} Hz, not {rate}")
    seconds = args.seconds if args.seconds is not None else 10.0
    if seconds > SIM_SECONDS_MAX:
        raise HostError(f"--seconds {seconds:g}: a simulated run is at most {SIM_SECONDS_MAX:g} s")
    relay = None
    if args.backend != "model":
        from sim.backends import default_clock
        relay = RelayConfig.from_args(args, clk_freq=default_clock(args.backend, args.pc_baud,
                                                                   args.imu_baud))
        for w in relay.warnings():
            _warn(w)
    check_new_log(args.output, args.force)
    pc_send = ()
    if args.status_request_s is not None:
        from protocol.status import STATUS_REQUEST
        pc_send = tuple((t, STATUS_REQUEST) for t in sim_status_requests(seconds,
                                                                         args.status_request_s))

    # in-process runs stop at a signal and keep what was sent; icarus runs in its own process
    keeps_on_stop = args.backend in ("model", "amaranth", "verilator")

    def on_start():
        if not args.quiet:
            keeps = " and keeps what was sent" if keeps_on_stop else ""
            print(f"host: simulating {args.sim!r} for {seconds:g} s on {args.backend} "
                  f"(Ctrl-C stops{keeps})", file=sys.stderr, flush=True)
    if keeps_on_stop:               # Ctrl-C / SIGTERM stop the run and keep what it sent
        with _StopFlag() as flag:
            raw, meta, truth = _sim_run(args.sim, seconds, rate, args.sensitivity or 1.5,
                                        args.seed, args.backend, relay, flag=flag,
                                        on_start=on_start, pc_send=pc_send)
            return _write_sim(args, raw, meta, truth)
    try:                            # icarus returns its stream only at the end
        raw, meta, truth = _sim_run(args.sim, seconds, rate, args.sensitivity or 1.5, args.seed,
                                    args.backend, relay, on_start=on_start, pc_send=pc_send)
    except KeyboardInterrupt:
        raise HostError("interrupted: a board backend delivers its stream only when it ends; "
                        "nothing was written") from None
    with _StopFlag():
        return _write_sim(args, raw, meta, truth)


def _write_sim(args, raw, meta, truth):
    from protocol.decode import decode_bytes
    from protocol.log import csv_path, write_log
    decoded = decode_bytes(raw)
    cal = _calibration_for(meta, cal_path=args.calibration)
    write_log(args.output, raw, meta, truth, force=args.force,
              csv=(decoded, cal, _csv_times(decoded, meta, None)))
    if decoded.status:              # a --status relay: NAME.status.csv and the last one, as a port
        from protocol.log import status_csv_path, status_summary, update_meta, write_status_csv
        write_status_csv(status_csv_path(args.output), decoded)
        update_meta(args.output, relay_status=status_summary(decoded))
    _Progress(args.quiet).update(len(raw), decoded.stats, force=True)
    early = f", stopped early at {meta['stopped_early_s']:g} s" if "stopped_early_s" in meta else ""
    print(f"wrote {args.output} ({len(raw)} bytes{early}), {csv_path(args.output)}", file=sys.stderr)
    return 0


# --- analyze / calibrate / config ------------------------------------------------
def _load_decoded(path):
    from protocol.decode import decode_bytes
    from protocol.log import read_log
    log = read_log(path)
    decoded = decode_bytes(log.raw)
    if decoded.stats.frames == 0:
        raise HostError(f"{path}: no IMU frames in {len(log.raw)} bytes (not an atomic-imu log?)")
    return log, decoded


def _rate_for(meta, arg_rate):
    from host.calibration import ConfigTracker
    if arg_rate:
        return arg_rate, "given"
    if meta and meta.get("rate_hz"):
        return meta["rate_hz"], "log metadata"
    tracked = ConfigTracker().feed(bytes((meta or {}).get("config_bytes", [])))
    if tracked.rate_hz:
        return tracked.rate_hz, "configuration bytes"
    if meta and meta.get("measured_rate_hz"):
        return meta["measured_rate_hz"], "frame arrival times while recording"
    return None, None


def cmd_analyze(args):
    from host.analyze import analyze, format_summary
    log, decoded = _load_decoded(args.log)
    rate, rate_src = _rate_for(log.meta, args.rate)
    if rate is None:
        raise HostError(f"{args.log}: sample rate unknown (no metadata); give --rate")
    cal = _calibration_for(log.meta, args.sensitivity, args.calibration)
    outdir = args.output or (os.path.splitext(args.log)[0] + "_figures")
    _check_figure_dir(outdir, args.force)
    paths, summary = analyze(decoded, cal, rate, outdir, truth=log.truth)
    print(format_summary(summary, args.log))
    print(f"rate from {rate_src}; figures in {outdir}: {len(paths)} PNG")
    return 0


def _check_figure_dir(outdir, force):
    """The figure folder may hold earlier figures (replaced), nothing else of analyze's names."""
    from host.analyze import FIGURES
    from protocol.outputs import OutputError, check_folder, check_output, is_png
    if os.path.lexists(outdir) and not os.path.isdir(outdir):
        raise OutputError(f"{outdir} exists and is not a folder (figures go into a folder)")
    if not os.path.isdir(outdir):
        check_folder(os.path.dirname(os.path.abspath(outdir)), f" (for {outdir})")
        return
    check_folder(outdir)
    for name in FIGURES:
        check_output(os.path.join(outdir, name + ".png"), force, same_kind=is_png)


def _is_calibration(path):
    from host.calibration import Calibration, CalibrationError
    try:
        Calibration.load(path)
        return True
    except (CalibrationError, ValueError, OSError):
        return False


def cmd_calibrate(args):
    from host.calibration import calibrate_static
    from protocol.outputs import check_output
    if os.path.abspath(args.output) == os.path.abspath(args.log):
        raise HostError(f"-o {args.output} is the capture itself")
    check_output(args.output, args.force, same_kind=_is_calibration)
    if args.send:                   # a wrong port fails before the calibration file is written
        from host import serial_io
        serial_io.open_port(args.send, args.baud).close()
    log, decoded = _load_decoded(args.log)
    base = _calibration_for(log.meta, args.sensitivity)
    if args.skip >= len(decoded.samples):
        raise HostError(f"--skip {args.skip}: {args.log} has only {len(decoded.samples)} frames")
    samples = decoded.samples[args.skip:]
    rate, _ = _rate_for(log.meta, None)
    cal = calibrate_static(samples, base, up=(0.0, 0.0, 1.0) if args.flat else None, rate_hz=rate)
    from protocol.outputs import replace_atomically
    replace_atomically(args.output, cal.save)
    print(f"acc bias (counts, ax ay az): {', '.join(f'{v:.2f}' for v in cal.acc_bias)}")
    print(f"gyro bias (counts, pitch roll yaw): {', '.join(f'{v:.2f}' for v in cal.gyro_bias)}")
    n = cal.noise
    print("noise: not measured (sample rate unknown or capture < 5 s)" if n is None else
          f"noise: gyro ARW {n.gyro_arw:.3g} rad/s/sqrt(Hz), rate random walk {n.gyro_rrw:.3g} "
          f"rad/s/sqrt(s), accelerometer VRW {n.acc_vrw:.3g} m/s^2/sqrt(Hz)")
    print(cal.note)
    print(f"wrote {args.output}")
    if args.send:
        _send_to_fpga(args, cal)
    return 0


def _send_to_fpga(args, cal):
    """--send PORT: the calibration into the FPGA's Kalman registers, each write acknowledged."""
    from host import serial_io
    from host.fpga_calibration import NoAcknowledgement, register_values, send_calibration
    port = serial_io.open_port(args.send, args.baud)
    try:
        n = send_calibration(port, register_values(cal), timeout=args.ack_timeout)
    except NoAcknowledgement as e:
        raise HostError(str(e)) from None
    finally:
        port.close()
    print(f"wrote {n} calibration registers to the FPGA on {args.send} (each acknowledged)")


def cmd_config(args):
    from host import serial_io
    if args.run and not args.stock:
        _warn("--run applies to --stock only (the thesis's byte starts the IMU by itself)")
    msg = serial_io.config_message(args.sensitivity, args.rate, stock=args.stock, run=args.run)
    port = serial_io.open_port(args.port, args.baud)
    try:
        serial_io.send(port, msg)
    finally:
        port.close()
    print(f"sent {msg.hex(' ')} to {args.port}", file=sys.stderr)
    return 0


def build_parser(with_view=True):
    from host.serial_io import DEFAULT_BAUD
    p = OneLineParser(prog="python -m host", description="Atomic IMU host tools")
    sub = p.add_subparsers(dest="cmd", required=True)
    baud_help = f"baud rate (default {DEFAULT_BAUD}; a real IMU runs at {IMU_BAUD:.0f})"

    r = sub.add_parser("record", help="record the PC byte stream to NAME.bin plus NAME.csv")
    src = r.add_mutually_exclusive_group(required=True)
    src.add_argument("--port", help="serial device or pyserial URL")
    src.add_argument("--sim", metavar="MOTION", help="run the simulated board with this motion")
    r.add_argument("-o", "--output", required=True,
                   help="log file NAME.bin (with NAME.bin.meta.json, NAME.csv; refused when any "
                        "of them exists)")
    r.add_argument("--force", action="store_true",
                   help="replace an existing log of that name (all its files)")
    r.add_argument("--baud", type=BAUD, default=DEFAULT_BAUD, help=with_range(baud_help, BAUD))
    r.add_argument("--seconds", type=RECORD_SECONDS,
                   help=with_range(f"stop after this long (sim: simulated seconds, default 10, "
                                   f"at most {SIM_SECONDS_MAX:g})", RECORD_SECONDS))
    r.add_argument("--sensitivity", type=_sensitivity,
                   help=with_range("configure the range first (g)", _sensitivity))
    r.add_argument("--rate", type=int, choices=RATE_CHOICES,
                   help="configure the rate first (Hz; thesis byte or stock key rates; sim "
                        "default 200)")
    r.add_argument("--stock", action="store_true", help="configure with the stock keys, then '#'")
    r.add_argument("--backend", choices=SIM_BACKENDS, default="model",
                   help="with --sim: firmware+sensor model only (default, fast) or the whole "
                        "board on a simulator backend")
    r.add_argument("--seed", type=SEED, default=0,
                   help=with_range("with --sim: sensor unit and noise seed", SEED))
    r.add_argument("--calibration", help="calibration file for the CSV's SI columns")
    r.add_argument("--status-request-s", type=STATUS_REQUEST_S, metavar="S",
                   help=with_range("ask a --status relay for its counters (the byte 0x05) at "
                                   "the start, every S seconds and at the stop; 0: at the start "
                                   "and the stop only", STATUS_REQUEST_S))
    r.add_argument("-q", "--quiet", action="store_true")
    RelayConfig.add_arguments(r, title="simulated relay (--sim with --backend amaranth, icarus "
                                       "or verilator; default clock as in python -m sim.board)")
    r.set_defaults(fn=cmd_record)

    a = sub.add_parser("analyze", help="figures 20-29 and a summary of a log")
    a.add_argument("log")
    a.add_argument("-o", "--output", help="figure folder (default NAME_figures); earlier "
                   "figures in it are replaced, any other file of those names is refused")
    a.add_argument("--force", action="store_true", help="replace non-figure files of the "
                   "figures' names")
    a.add_argument("--rate", type=ANALYZE_RATE,
                   help=with_range("sample rate if the log has no metadata (Hz)", ANALYZE_RATE))
    a.add_argument("--sensitivity", type=_sensitivity,
                   help=with_range("accelerometer range in force (g); default: the log's metadata "
                                   "or configuration bytes, else the calibration file's, else 1.5",
                                   _sensitivity))
    a.add_argument("--calibration", help="calibration file from `calibrate` (biases, scales)")
    a.set_defaults(fn=cmd_analyze)

    c = sub.add_parser("calibrate", help="biases from a static capture -> calibration file")
    c.add_argument("log")
    c.add_argument("-o", "--output", required=True,
                   help="calibration file (JSON); replaces only an earlier calibration file")
    c.add_argument("--force", action="store_true", help="replace OUTPUT whatever it is")
    c.add_argument("--sensitivity", type=_sensitivity,
                   help=with_range("accelerometer range in force (g)", _sensitivity))
    c.add_argument("--skip", type=SKIP, default=0,
                   help=with_range("ignore this many first frames (fewer than the log has)", SKIP))
    c.add_argument("--flat", action="store_true",
                   help="the board lay flat (z up) during the capture, as in the thesis; "
                        "default: trust the measured gravity direction")
    c.add_argument("--send", metavar="PORT",
                   help="also write the offsets into a --kalman FPGA's registers on PORT")
    c.add_argument("--baud", type=BAUD, default=DEFAULT_BAUD, help=with_range(baud_help, BAUD))
    c.add_argument("--ack-timeout", type=ACK_TIMEOUT, default=1.0, metavar="S",
                   help=with_range("with --send: seconds to wait for each write's "
                                   "acknowledgement", ACK_TIMEOUT))
    c.set_defaults(fn=cmd_calibrate)

    g = sub.add_parser("config", help="send sensitivity and rate to the IMU")
    g.add_argument("--port", required=True)
    g.add_argument("--baud", type=BAUD, default=DEFAULT_BAUD, help=with_range(baud_help, BAUD))
    g.add_argument("--sensitivity", type=_sensitivity, required=True,
                   help=with_range("range (g)", _sensitivity))
    g.add_argument("--rate", type=int, choices=RATE_CHOICES, required=True,
                   help="rate (Hz; thesis byte or stock key rates)")
    g.add_argument("--stock", action="store_true", help="stock keys instead of the thesis's byte")
    g.add_argument("--run", action="store_true", help="with --stock: also send '#' (start)")
    g.set_defaults(fn=cmd_config)
    from host.data_cli import add_export_parser, add_stream_parser
    add_export_parser(sub)                          # host/export.py: csv, hdf5, mcap, rosbag2
    add_stream_parser(sub)                          # host/stream.py: live to LSL
    if not with_view:               # listed only; its own parser loads when it is asked for
        v = sub.add_parser("view", help="live viewer in the browser (python -m host view --help)")
        v.set_defaults(fn=lambda a: main(["view", "--help"]))
        return p
    try:                            # the live viewer's subcommand (host/view, another module);
        from host.view.cli import add_view_parser     # a broken viewer must not take the
        add_view_parser(sub)                          # other commands down with it
    except Exception:
        if os.environ.get("HOST_DEBUG"):
            raise
    return p


def main(argv=None):
    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    # exits 2 with a one-line usage error
    args = build_parser(with_view=bool(argv) and argv[0] == "view").parse_args(argv)
    from host.calibration import CalibrationError
    from protocol.log import LogError
    from host.serial_io import PortError
    try:
        return args.fn(args)
    except BrokenPipeError:         # output piped into `head` and the like: stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except ConfigError as e:        # a bad relay option: a usage error
        _err(str(e))
        return 2
    except (HostError, LogError, CalibrationError, PortError, ValueError, OSError) as e:
        if os.environ.get("HOST_DEBUG"):
            raise
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        if isinstance(e, OSError) and not isinstance(e, PortError) and e.strerror:
            msg = f"{e.filename or ''}: {e.strerror}".lstrip(": ")
        _err(msg)
        return 1
    except KeyboardInterrupt:
        _err("interrupted")
        return 130
    except Exception as e:      # a bug: still one line, HOST_DEBUG=1 shows the traceback
        if os.environ.get("HOST_DEBUG"):
            raise
        _err(f"internal error: {type(e).__name__}: {e}")
        return 1
