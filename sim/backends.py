"""The simulated board run, independent of the simulator that runs the gateware.

`drive(io, scenario)` is the whole co-simulation, written once: the Atomic IMU firmware model
(sim.imu_model) talks to the imu_relay through bit-level UART lines, a user presses the
configure button (with contact bounce) and the PC's line is recorded. `io` is a small adapter
over one simulator (the Verilated library in sim/native_board.py; Amaranth here; cocotb on
Icarus/Verilator in sim/backends_cocotb.py): inputs are scheduled at exact times ahead, and
`run_until` runs the relay to a time or to the next imu_tx change. The native adapter applies
the schedule in C++, so Python wakes per window of the IMU's line (see `drive`) or per imu_tx
event; the cocotb and Amaranth adapters (EventIO) wake their testbench per scheduled input.
Times are integer picoseconds on the simulator side and exact fractions of a second on the
model side (the IMU's 10 MHz cycles and the relay's clock edges are whole picoseconds).
"""
import heapq
import math
from array import array
import time
from dataclasses import dataclass, field
from fractions import Fraction

from protocol import COUNTER_MODULO, FRAME_LEN, config_byte_for
from gateware.config import BAUD_MIN, CLK_FREQ_RANGE, ConfigError, RelayConfig
from protocol.attitude import ATT_LEN
from protocol.status import STATUS_LEN
from sim.uart_line import PS, LineReceiver, byte_transitions, encode_at
from sim.uart_line import to_ps as _ps
from sim.accounting import imu_part

__all__ = ["Scenario", "default_clock", "AMARANTH_CLOCK_X", "drive", "summarize", "finish", "truth_for", "bounce_pattern", "BACKENDS",
           "run_backend", "run_amaranth", "COUNTER_NAMES", "ATT_COUNTER_NAMES"]

BACKENDS = ("verilator", "icarus", "amaranth", "verilator-cocotb")
COUNTER_NAMES = ("good_frames", "bad_frames", "missing")
ATT_COUNTER_NAMES = ("att_sent", "att_dropped")     # relay.pc_merge's, with kalman=True


AMARANTH_CLOCK_X = 16      # the Python simulator's default relay clock: 16 x the faster baud


def default_clock(backend, pc_baud=None, imu_baud=None):
    """The relay clock of a board run on `backend` when the user gives none: the real 100 MHz
    on the Verilog simulators, the slowest legal one (16 x the faster of the two bauds) on
    Amaranth's. A baud out of range is left for RelayConfig to report under its own flag."""
    if backend != "amaranth":
        return RelayConfig.clk_freq
    lo, hi = BAUD_MIN, CLK_FREQ_RANGE[1] / AMARANTH_CLOCK_X
    bauds = [RelayConfig.pc_baud if pc_baud is None else pc_baud,
             RelayConfig.imu_baud if imu_baud is None else imu_baud]
    bauds = [b for b in bauds if isinstance(b, (int, float)) and lo <= b <= hi]
    return AMARANTH_CLOCK_X * max(bauds or [RelayConfig.pc_baud])


@dataclass
class Scenario:
    motion: str = "pitch-swing"
    seconds: float = 5.0
    rate: int = 300                       # Hz, one of protocol.RATES_HZ
    sensitivity: float = 1.5              # g, one of protocol.SENSITIVITIES_G
    relay: RelayConfig = RelayConfig()    # the relay under test (its imu_baud is its setting;
                                          # the IMU model always runs at 113 636 baud)
    press_s: float = 0.005                # button pressed at, s
    hold_s: float = 0.030                 # button held for, s
    imu_boot_s: float = 0.4               # the firmware's power-up blink
    seed: int = 0
    vcd: str = None
    faults: str = None                    # a sim.faults SPEC on the IMU line
    window_ms: float = 5.0                # optimistic IMU-line windows (0: always safe ones)
    imu: str = "model"                    # "model" (sim.imu_model) or "avr" (the ELF in simavr)
    firmware: str = None                  # with imu="avr": an ELF other than firmware/'s build
    # an object whose `stop` turns true to end the run early, keeping what was sent (host record
    # --sim's Ctrl-C); honoured by the in-process backends (amaranth, verilator)
    stop: object = field(default=None, compare=False, repr=False)
    # bytes the PC sends to the relay on pc_rx: ((t_s, byte), ...) at the relay's pc_baud, e.g.
    # protocol.status.STATUS_REQUEST (host record --status-request-s)
    pc_send: tuple = ()

    def __post_init__(self):
        if isinstance(self.relay, dict):  # from JSON (the cocotb backends' scenario file)
            self.relay = RelayConfig(**self.relay)
        if not isinstance(self.relay, RelayConfig):
            raise TypeError(f"Scenario.relay must be a RelayConfig, not {self.relay!r}")
        if not (self.imu_boot_s >= 0):
            raise ConfigError(f"--imu-boot-s must be >= 0, not {self.imu_boot_s}")
        self.pc_send = tuple(sorted((float(t), int(b)) for t, b in self.pc_send))   # (JSON: lists)
        if any(not (0 <= t <= self.seconds and 0 <= b <= 255) for t, b in self.pc_send):
            raise ConfigError(f"Scenario.pc_send: bytes 0..255 at 0..{self.seconds:g} s")
        if self.relay.kalman and self.rate > self.relay.max_frame_rate:
            raise ConfigError(f"--rate {self.rate} is above --max-frame-rate "
                              f"{self.relay.max_frame_rate:g}, which the Kalman relay is built for")
        # Simulators step whole picoseconds: use the clock of the whole-ps half period at or
        # below the asked one's (1.8432 MHz becomes 1.843202... MHz: never slower, so a clock
        # of exactly 16 x the baud stays legal) and give the relay that same clock.
        exact = PS / self.relay.clk_freq / 2
        half = max(1, round(exact) if abs(exact - round(exact)) < 1e-6 else math.floor(exact))
        if PS / (2 * half) != self.relay.clk_freq:
            self.relay = self.relay.replace(clk_freq=PS / (2 * half))

    @property
    def half_period_ps(self):
        return round(PS / self.relay.clk_freq / 2)     # whole already (__post_init__)

    @property
    def switches(self):
        return config_byte_for(self.sensitivity, self.rate) & 0x0F


def bounce_pattern(press_s, hold_s):
    """Button contact (time s, level): a bouncy press, a hold, a bouncy release."""
    ms = Fraction(1, 1000)
    t0 = Fraction(press_s).limit_denominator(10**9)
    press = [(0, 1), (ms / 5, 0), (ms / 2, 1), (ms * 7 / 10, 0), (ms * 11 / 10, 1),
             (ms * 13 / 10, 0), (ms * 2, 1)]
    t1 = t0 + Fraction(hold_s).limit_denominator(10**9)
    release = [(0, 0), (ms / 4, 1), (ms * 6 / 10, 0), (ms, 1), (ms * 16 / 10, 0)]
    return [(t0 + dt, lv) for dt, lv in press] + [(t1 + dt, lv) for dt, lv in release]


def _make_imu(sc):
    from sim.motion import make_motion
    from sim.sensor import SensorSource
    motion = make_motion(sc.motion, seconds=max(sc.seconds, 0.01) + 0.1, seed=sc.seed)
    source = SensorSource(motion, seed=sc.seed)
    if sc.imu == "avr":                   # the real program in simavr
        from sim.imu_avr import AvrIMU
        return AvrIMU(source, boot_s=sc.imu_boot_s, exact_time=True, elf=sc.firmware), source
    from sim.imu_model import AtomicIMU
    return AtomicIMU(source, boot_s=sc.imu_boot_s, exact_time=True), source


class SpeculationFailed(RuntimeError):
    """imu_tx moved while the IMU model had run ahead of it (see drive)."""


class EventIO:
    """What `drive` needs from a simulator whose testbench must wake for every input change:
    scheduled inputs are kept here and applied when their time comes. Subclasses provide
    now_ps, set, get, wait (until a time or an imu_tx change) and wait_time."""

    def __init__(self):
        self._events = []            # heap of (t_ps, seq, pin, value)
        self._seq = 0
        self._imu_tx = 1

    def schedule(self, name, t_ps, value):
        heapq.heappush(self._events, (t_ps, self._seq, name, value))
        self._seq += 1

    def schedule_many(self, name, changes):
        for t_ps, value in changes:
            self.schedule(name, t_ps, value)

    async def run_until(self, t_ps, stop_on_imu_tx=True):
        """Run every time step before `t_ps`; return the new imu_tx edges [(t_ps, level)]
        (with `stop_on_imu_tx`, at the first one, its time step complete)."""
        ev = self._events
        while True:
            nxt = ev[0][0] if ev and ev[0][0] < t_ps else t_ps
            now = self.now_ps()
            if nxt > now:
                if stop_on_imu_tx:
                    await self.wait(nxt)
                else:
                    await self.wait_time(nxt)
                now = self.now_ps()
            while ev and ev[0][0] <= now:
                _, _, name, value = heapq.heappop(ev)
                self.set(name, value)
            level = self.get("imu_tx")
            if level != self._imu_tx:
                self._imu_tx = level
                if stop_on_imu_tx:
                    return [(now, level)]
            if now >= t_ps:
                return []


def run_sync(coro):
    """Run a coroutine whose awaits never suspend (the native backend's)."""
    try:
        coro.send(None)
    except StopIteration as e:
        return e.value
    raise RuntimeError("a native board run awaited a simulator trigger")


async def drive(io, sc):
    """Run scenario `sc` on adapter `io`; return the raw outcome (see `summarize`).

    The IMU's line is computed ahead in windows of 8 IMU bit times and scheduled on `io`: no
    character the relay starts on imu_tx can reach the IMU's program sooner (its receiver needs
    9.6 bits), so the IMU model may run that far without seeing it. While a character is on
    imu_tx the loop wakes at the IMU's own events instead, as a lock-step testbench would.
    `sc.faults` (a sim.faults SPEC) alters the IMU's line on its way to the relay.
    """
    from sim.faults import CleanLine, FaultPlan
    imu, source = _make_imu(sc)
    line = FaultPlan(sc.faults, sc.seed).line(sc, imu) if sc.faults else CleanLine()
    imu = line.imu(imu)                      # a drifting clock wraps the IMU's times
    wall, cpu = time.perf_counter(), time.process_time()
    model0 = io.model_cpu_s() if hasattr(io, "model_cpu_s") else 0
    io.set("sw", sc.switches)
    io.set("btn", 0)
    io.set("imu_rx", 1)
    io.set("pc_rx", 1)
    if sc.pc_send:                # ValueError if two characters would overlap on the line
        baud = Fraction(sc.relay.pc_baud).limit_denominator(10**6)
        io.schedule_many("pc_rx", [(_ps(t), lv) for t, lv in encode_at(
            ((Fraction(t).limit_denominator(10**9), b) for t, b in sc.pc_send), baud)])
    presses = bounce_pattern(sc.press_s, sc.hold_s)
    for t, lv in presses:
        io.schedule("btn", _ps(t), lv)
    end = _ps(sc.seconds)
    window = safe = _ps(Fraction(8) / imu.baud)
    # Optimistic windows: once the button's configuration byte has had time to go out (two
    # debounce windows and two characters after the last bounce), nothing the bench does
    # makes the relay send on imu_tx, so the IMU may run far ahead. If imu_tx moves anyway,
    # the run is void (SpeculationFailed) and run_backend repeats it with safe windows.
    calm = _ps(presses[-1][0] + Fraction(2 * sc.relay.debounce_ms / 1000).limit_denominator(10**6)
               + Fraction(20) / Fraction(sc.relay.imu_baud).limit_denominator(10**6))
    wide = _ps(Fraction(sc.window_ms / 1000).limit_denominator(10**6)) if sc.window_ms else 0
    mirror = LineReceiver(imu.baud, oversample=8)     # the IMU's receiver's view of imu_tx
    imu_tx_edges, wakeups = [], 0
    now = io.now_ps()
    # an IMU source that already runs ahead of what it is told (the simavr one runs the AVR
    # up to 9.5 bits past its RX horizon) gets no window of ours on top: lock-step
    lockstep = getattr(imu, "lookahead_bits", 0) > 0
    stopped_ps = None
    while now < end:
        if sc.stop is not None and sc.stop.stop:
            end = stopped_ps = now          # then the usual tail: nothing sent is cut off
            break
        busy = lockstep or mirror.next_done() is not None
        if busy:
            tn = imu.next_event_time()
            # rounded up, so that the IMU runs past its event even when a drifting clock
            # puts that event between two picoseconds
            target = min(end, max(now + 1, -(-tn.numerator * PS // tn.denominator))) \
                if tn is not None else end
        else:
            window = wide if wide and now >= calm else safe
            target = min(end, now + window)
            line.feed(imu.tx_transitions(Fraction(target, PS)))
        changes = line.emit(target)
        if changes and changes[0][0] < now:         # a drifting clock's sub-ps rounding
            changes = [(max(t, now), lv) for t, lv in changes]
        io.schedule_many("imu_rx", changes)
        edges = await io.run_until(target) if target > now else []
        wakeups += 1
        if edges and window > safe and edges[0][0] + safe < target:
            raise SpeculationFailed(f"imu_tx moved at {edges[0][0] / PS:.6f} s inside an "
                                    f"optimistic window")
        now = io.now_ps()
        if not (edges or busy):
            continue              # the IMU has run to `target` already and heard nothing
        t = Fraction(now, PS)
        new = [(Fraction(te, PS), lv) for te, lv in edges]
        imu_tx_edges += edges
        mirror.feed(new)
        mirror.decode(t)
        imu.rx_transitions(new, t)
        if busy:
            line.feed(imu.tx_transitions(t))

    # Let every character the firmware had handed to its UART by the end leave the IMU,
    # then let the relay drain; nothing new is started.
    line.feed(line.tail(imu, Fraction(end, PS)))
    last = end
    rest = line.emit(None)
    io.schedule_many("imu_rx", rest)
    last = max([last] + [t for t, _ in rest])
    if last > now:
        await io.run_until(last, stop_on_imu_tx=False)
    # 4 characters for the FIFO and the last IMU frame; with kalman, also its attitude frame
    # (computed within 200 cycles of the frame's end) and 2 characters of margin
    # and with --status a status frame that may be on the wire ahead of that IMU frame
    bits = 40 + (10 * ATT_LEN + 20 if sc.relay.kalman else 0) + (10 * STATUS_LEN if sc.relay.status else 0)
    pc_bit = Fraction(1) / Fraction(sc.relay.pc_baud).limit_denominator(10**6)
    await io.run_until(io.now_ps() + _ps(bits * pc_bit), stop_on_imu_tx=False)
    # a PC link slower than the IMU leaves a backlog in the FIFO: drain it too (2 characters
    # at a time, until pc_tx has been idle for 1.5 characters)
    backlog = sc.relay.pc_baud < imu.baud
    for _ in range(sc.relay.fifo_depth + 8 if backlog else 0):
        rx = io.pc_bytes(io.now_ps())
        if not rx or rx.t_done[-1] < io.now_ps() - _ps(15 * pc_bit):
            if io.get("pc_tx") == 1:
                break
        await io.run_until(io.now_ps() + _ps(20 * pc_bit), stop_on_imu_tx=False)
    end_ps = io.now_ps()
    model_cpu = getattr(io, "model_cpu_s", None)
    start = getattr(imu, "char_start_s", None) or (lambda c: Fraction(c, imu.cpu_hz))
    return {
        "scenario": sc, "imu": imu, "source": source, "faults": line.report(),
        "imu_bytes": bytes(b for _, b in imu.tx_log),
        "imu_starts_ps": array("Q", (_ps(start(c)) for c, _ in imu.tx_log)),
        "imu_bit_ps": _ps(Fraction(1) / imu.baud),
        "pc_rx": io.pc_bytes(end_ps), "imu_tx_edges": imu_tx_edges,
        "end_ps": end_ps, "wakeups": wakeups, "stopped_ps": stopped_ps,
        "counters": io.counters(), "led": io.get("led"), "status": io.status_log(),
        "wall_s": time.perf_counter() - wall,
        "cpu_s": time.process_time() - cpu, "model_cpu_s": model_cpu() - model0 if model_cpu
        else None,
        "model_cycles": io.model_cycles() if hasattr(io, "model_cycles") else None,
    }


class PcStream:
    """The bytes the PC received, compactly (an hour-long run holds millions): `data`, and
    per byte its start-bit time and stop-sample time in integer ps and a framing-error flag."""

    def __init__(self):
        self.data = bytearray()
        self.t_start, self.t_done = array("Q"), array("Q")
        self.framing_error = bytearray()

    def __len__(self):
        return len(self.data)

    def append(self, t_start, t_done, value, framing_error):
        self.data.append(value)
        self.t_start.append(t_start)
        self.t_done.append(t_done)
        self.framing_error.append(1 if framing_error else 0)


def decode_pc_line(edges, baud, end_ps):
    """PcStream of a line given as (t_ps, level) edges, decoded up to `end_ps`."""
    out = PcStream()
    for r in _decode_line(edges, baud, end_ps):
        out.append(_ps(r.t_start), int(r.t_done * PS), r.value, r.framing_error)
    return out


def _decode_line(edges, baud, end_ps):
    rx = LineReceiver(Fraction(baud).limit_denominator(10**6))
    rx.feed((Fraction(t, PS), lv) for t, lv in edges)
    return rx.decode(Fraction(end_ps, PS))


def summarize(out, backend):
    """The board run's report: what was sent, received, lost and counted."""
    from protocol.decode import StreamDecoder
    sc = out["scenario"]
    relay = sc.relay
    pc = bytes(out["pc_rx"].data)
    cfg = [r.value for r in _decode_line(out["imu_tx_edges"], relay.imu_baud, out["end_ps"])]

    def frames(data):
        dec = StreamDecoder()
        got = dec.feed(data) + dec.finish()
        return [f.counter for f in got if hasattr(f, "samples")], dec.stats
    sent, _ = frames(out["imu_bytes"])
    received, stats = frames(pc)
    acc = accounting(out)
    matched = acc["frames_delivered"] + acc["frames_corrupted"]
    cycles = out["end_ps"] * relay.clk_freq / PS
    wall = out["wall_s"]
    return {
        "backend": backend, "motion": sc.motion, "seconds": sc.seconds, "rate_hz": sc.rate,
        "sensitivity_g": sc.sensitivity, "clk_freq": relay.clk_freq, "imu_baud_actual":
        float(out["imu"].baud), "relay_imu_baud": relay.imu_baud, "pc_baud": relay.pc_baud,
        "config_bytes": cfg, "expected_config_byte": config_byte_for(sc.sensitivity, sc.rate),
        "frames_sent": len(sent), "frames_received": len(received),
        "frames_lost": len(sent) - matched,
        "frames_unexpected": acc["phantom"] + acc["duplicated"],
        "bytes_sent": len(out["imu_bytes"]), "bytes_received": len(pc),
        "stream_identical": pc == out["imu_bytes"],     # (not with kalman: attitude frames)
        "decoder": stats.as_dict(), "led": out["led"],
        "framer": {n: out["counters"][n] for n in COUNTER_NAMES},
        **({"pc_merge": {n: out["counters"][n] for n in ATT_COUNTER_NAMES}} if relay.kalman else {}),
        "imu_overruns": out["imu"].overruns, "frame_bytes": FRAME_LEN,
        "sim_seconds": out["end_ps"] / PS, "sim_cycles": int(cycles), "wakeups": out["wakeups"],
        "wall_s": round(wall, 3), "cycles_per_s": round(cycles / wall) if wall > 0 else None,
        # CPU of the co-simulation loop in this process, and of it inside the Verilated model
        "loop_cpu_s": round(out["cpu_s"], 3),
        "model_cpu_s": None if out["model_cpu_s"] is None else round(out["model_cpu_s"], 3),
        # the Verilated model's evaluated and skipped clock edges (profile figures)
        **({"model_cycles_evaluated": out["model_cycles"][0],
            "model_cycles_skipped": out["model_cycles"][1]} if out.get("model_cycles") else {}),
        "pc_bytes": pc, **acc,
        **({"stopped_early_s": out["stopped_ps"] / PS} if out.get("stopped_ps") is not None else {}),
        # (the attitude frames of a --kalman relay taken out too)
        **({"stream_identical_without_status": imu_part(pc) == out["imu_bytes"]}
           if relay.status else {}),
    }


def accounting(out):
    """sim.accounting's fate of every sent frame, and the fault figures."""
    from gateware.layouts import unpack_status
    from sim.accounting import account
    faults = out["faults"]
    status = out["status"]
    acc, _ = account(out["imu_bytes"], out["imu_starts_ps"], out["imu_bit_ps"], out["pc_rx"],
                     status, faults["intervals"])
    final = unpack_status(status[-1][1] if status else 0)
    acc.pop("frames_sent")
    saturated = sorted(k for k, v in final.items() if v == 0xFFFF)
    if out["scenario"].relay.status:
        from sim.accounting import telemetry
        acc["telemetry"] = telemetry(out["pc_rx"], status, PS / out["scenario"].relay.pc_baud)
    return {**acc, "relay_status": final, "status_saturated": saturated,
            "faults": {"spec": faults["faults"], "counts": faults.get("counts", {})}}


def truth_for(out):
    """Ground truth per sent frame (protocol.log truth format)."""
    import numpy as np
    src = out["source"]
    mt = src.motion.truth()
    n = out["imu"].frames_sent
    idx = np.array([i for _, i, _ in src.log[:n]], dtype=np.int64)
    return {"t": np.array([float(t) for t, _, _ in src.log[:n]]),
            "counter": np.arange(n) % COUNTER_MODULO,
            "pitch": mt["pitch"][idx], "roll": mt["roll"][idx],
            "gravity": mt["gravity_body"][idx]}


def finish(out, backend):
    """(summary, truth) of a finished run: plain data, safe to pickle across processes."""
    summary, truth = summarize(out, backend), truth_for(out)
    if out["scenario"].relay.kalman:
        from sim.board_kalman import attitude_summary
        summary["kalman"] = True
        summary.update(attitude_summary(out["imu_bytes"], summary["pc_bytes"],
                                        out["scenario"], truth))
    return summary, truth


# --- Amaranth simulator backend ---------------------------------------------------------------

def _engine_now_ps(ctx):
    # Amaranth 0.5 has no public clock read-out for testbenches; the engine counts fs.
    return ctx._engine.now // 1000


class _AmaranthIO(EventIO):
    def __init__(self, ctx, relay, pc_edges):
        super().__init__()
        self.ctx, self.relay = ctx, relay
        self.pc_edges = pc_edges
        self._pins = {"imu_rx": relay.imu_rx, "btn": relay.btn, "sw": relay.sw,
                      "pc_rx": relay.pc_rx, "imu_tx": relay.imu_tx, "pc_tx": relay.pc_tx, "led": relay.led}

    def now_ps(self):
        return _engine_now_ps(self.ctx)

    def set(self, name, value):
        self.ctx.set(self._pins[name], value)

    def get(self, name):
        return self.ctx.get(self._pins[name])

    async def wait(self, until_ps):
        await self.ctx.delay((until_ps - self.now_ps()) / PS).changed(self.relay.imu_tx)

    async def wait_time(self, until_ps):
        await self.ctx.delay((until_ps - self.now_ps()) / PS)

    def pc_bytes(self, end_ps):
        return decode_pc_line(self.pc_edges, self.relay.config.pc_baud, end_ps)

    def status_log(self):
        return self.status_changes

    def counters(self):
        from sim.runner import unpack_counters
        return unpack_counters(self.ctx.get(self.relay.status.as_value()),
                               self.relay.kalman is not None)


def run_amaranth(sc):
    from amaranth.sim import Simulator
    from gateware.relay import IMURelay
    relay = IMURelay(sc.relay)
    sim = Simulator(relay)
    sim.add_clock(2 * sc.half_period_ps / PS)
    result, pc_edges = {}, []

    status = []

    async def pc_monitor(ctx):
        async for (level,) in ctx.changed(relay.pc_tx):
            pc_edges.append((_engine_now_ps(ctx), level))

    async def status_monitor(ctx):
        async for (value,) in ctx.changed(relay.status.as_value()):
            status.append((_engine_now_ps(ctx), value))

    async def bench(ctx):
        io = _AmaranthIO(ctx, relay, pc_edges)
        io.status_changes = status
        result["out"] = await drive(io, sc)

    sim.add_testbench(bench)
    sim.add_testbench(pc_monitor, background=True)
    sim.add_testbench(status_monitor, background=True)
    if sc.vcd:
        with sim.write_vcd(sc.vcd):
            sim.run()
    else:
        sim.run()
    return result["out"]


def fastest_backend():
    """The fastest simulator installed: verilator, else icarus, else amaranth."""
    from sim import runner
    for backend, sim in (("verilator", "verilator"), ("icarus", "icarus")):
        try:
            runner.simulator_env(sim)
            if backend == "verilator" and runner.native_toolchain_missing():
                continue
            return backend
        except (runner.IcarusMissing, runner.VerilatorMissing):
            pass
    return "amaranth"


def run_backend(backend, sc):
    """Run `sc` on `backend`; return (summary, truth)."""
    if backend == "amaranth":
        return finish(run_amaranth(sc), backend)
    try:
        return _run_backend(backend, sc)
    except SpeculationFailed:
        from dataclasses import replace
        return _run_backend(backend, replace(sc, window_ms=0))


def _run_backend(backend, sc):
    if backend == "verilator":
        from sim.native_board import run_native
        return finish(run_native(sc), backend)
    if backend in ("icarus", "verilator-cocotb"):
        from sim.backends_cocotb import run_cocotb
        return run_cocotb(backend.split("-")[0], sc)
    raise ValueError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
