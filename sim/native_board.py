"""The `verilator` board-run backend: the Verilated relay as a shared library, stepped by Python.

sim/verilator_board.cpp wraps the model with its clock, an input-event queue, an ideal pc_tx
receiver and a log of the relay's status port. `drive` (sim.backends) schedules the IMU line
and the button ahead and runs the model to the next moment the IMU model must see imu_tx, so
Python wakes per window of IMU bits or per imu_tx event, never per clock or per line edge, and
receives the PC stream as whole bytes with their times.
"""
import ctypes
from fractions import Fraction

from sim import runner
from sim.backends import PcStream, drive, run_sync

__all__ = ["NativeBoard", "run_native"]

_u64, _u8, _u32 = ctypes.c_uint64, ctypes.c_uint8, ctypes.c_uint32
_SIGS = {
    "board_new": ([_u64], ctypes.c_void_p),
    "board_free": ([ctypes.c_void_p], None),
    "board_port_count": ([], ctypes.c_int),
    "board_port_name": ([ctypes.c_int], ctypes.c_char_p),
    "board_status_words": ([], ctypes.c_int),
    "board_schedule": ([ctypes.c_void_p, ctypes.c_int, _u64, _u64], ctypes.c_int),
    "board_schedule_many": ([ctypes.c_void_p, ctypes.c_int, ctypes.c_size_t, ctypes.POINTER(_u64),
                             ctypes.POINTER(_u8)], ctypes.c_int),
    "board_run": ([ctypes.c_void_p, _u64, ctypes.c_int], ctypes.c_int),
    "board_now": ([ctypes.c_void_p], _u64),
    "board_run_cpu_ns": ([], _u64),
    "board_evals": ([ctypes.c_void_p], _u64),
    "board_skipped": ([ctypes.c_void_p], _u64),
    "board_skip_idle": ([ctypes.c_void_p, ctypes.c_int], ctypes.c_int),
    "board_get": ([ctypes.c_void_p, ctypes.c_int], _u64),
    "board_pc_baud": ([ctypes.c_void_p, _u64, _u64], None),
    "board_pc_take": ([ctypes.c_void_p, _u64, ctypes.POINTER(_u64), ctypes.POINTER(_u64),
                       ctypes.POINTER(_u8), ctypes.POINTER(_u8), ctypes.c_size_t],
                      ctypes.c_size_t),
    "board_pc_glitches": ([ctypes.c_void_p], _u64),
    "board_imu_tx_take": ([ctypes.c_void_p, ctypes.POINTER(_u64), ctypes.POINTER(_u8),
                           ctypes.c_size_t], ctypes.c_size_t),
    "board_status_read": ([ctypes.c_void_p, ctypes.POINTER(_u32)], ctypes.c_int),
    "board_status_take": ([ctypes.c_void_p, ctypes.POINTER(_u64), ctypes.POINTER(_u32),
                           ctypes.c_size_t], ctypes.c_size_t),
}
_LIBS = {}


def _load(path):
    lib = _LIBS.get(path)
    if lib is None:
        lib = ctypes.CDLL(str(path))
        for name, (args, res) in _SIGS.items():
            f = getattr(lib, name)
            f.argtypes, f.restype = args, res
        _LIBS[path] = lib
    return lib


class NativeBoard:
    """One Verilated relay, its clock of half period `half_ps`, pc_tx decoded at `pc_baud`."""

    CHUNK = 4096

    def __init__(self, lib_path, half_ps, pc_baud, skip=True):
        self.lib = lib = _load(lib_path)
        self.h = lib.board_new(half_ps)
        # skip=False: evaluate every clock cycle (the reference the skipping is tested against)
        self.skips = bool(lib.board_skip_idle(self.h, 1 if skip else 0)) and skip
        self.pins = {lib.board_port_name(i).decode(): i for i in range(lib.board_port_count())}
        self.status_words = lib.board_status_words()
        baud = Fraction(pc_baud).limit_denominator(10**6)
        lib.board_pc_baud(self.h, baud.numerator, baud.denominator)
        self._pc = PcStream()
        self._status = []

    def close(self):
        if self.h:
            self.lib.board_free(self.h)
            self.h = None

    def schedule(self, name, t_ps, value):
        if self.lib.board_schedule(self.h, self.pins[name], t_ps, value) != 0:
            raise ValueError(f"{name} scheduled at {t_ps} ps, before the model's time")

    def schedule_many(self, name, changes):
        n = len(changes)
        if not n:
            return
        t, v = (_u64 * n)(*[c[0] for c in changes]), (_u8 * n)(*[c[1] for c in changes])
        if self.lib.board_schedule_many(self.h, self.pins[name], n, t, v) != 0:
            raise ValueError(f"{name} scheduled before the model's time")

    def run(self, until_ps, stop_on_imu_tx=True):
        return self.lib.board_run(self.h, until_ps, 1 if stop_on_imu_tx else 0)

    @property
    def now_ps(self):
        return self.lib.board_now(self.h)

    def get(self, name):
        return self.lib.board_get(self.h, self.pins[name])

    def imu_tx_edges(self):
        n = self.CHUNK
        t, lv = (_u64 * n)(), (_u8 * n)()
        out = []
        while True:
            k = self.lib.board_imu_tx_take(self.h, t, lv, n)
            out += [(t[i], lv[i]) for i in range(k)]
            if k < n:
                return out

    def pc_take(self, until_ps):
        """Decode pc_tx up to `until_ps`; return every byte so far (a PcStream)."""
        n, out = self.CHUNK, self._pc
        ts, td, v, fe = (_u64 * n)(), (_u64 * n)(), (_u8 * n)(), (_u8 * n)()
        while True:
            k = self.lib.board_pc_take(self.h, until_ps, ts, td, v, fe, n)
            out.t_start.extend(ts[:k])
            out.t_done.extend(td[:k])
            out.data.extend(bytes(v[:k]))
            out.framing_error.extend(bytes(fe[:k]))
            if k < n:
                return out

    def status(self):
        """The status port now, as one integer."""
        w = max(1, self.status_words)
        words = (_u32 * w)()
        self.lib.board_status_read(self.h, words)
        return sum(words[j] << (32 * j) for j in range(w))

    def status_take(self):
        """Every change of the status port so far: [(t_ps, value)]."""
        n, w = self.CHUNK, max(1, self.status_words)
        t, words = (_u64 * n)(), (_u32 * (n * w))()
        while True:
            k = self.lib.board_status_take(self.h, t, words, n)
            for i in range(k):
                v = 0
                for j in range(w):
                    v |= words[i * w + j] << (32 * j)
                self._status.append((t[i], v))
            if k < n:
                return self._status


class _NativeIO:
    """The `drive` adapter: every await returns at once (nothing to yield to)."""

    def __init__(self, board, kalman):
        self.b, self.kalman = board, kalman

    def now_ps(self):
        return self.b.now_ps

    def set(self, name, value):
        self.b.schedule(name, self.b.now_ps, value)

    def schedule(self, name, t_ps, value):
        self.b.schedule(name, t_ps, value)

    def schedule_many(self, name, changes):
        self.b.schedule_many(name, changes)

    def get(self, name):
        return self.b.get(name)

    async def run_until(self, t_ps, stop_on_imu_tx=True):
        self.b.run(t_ps, stop_on_imu_tx)
        return self.b.imu_tx_edges()

    def pc_bytes(self, end_ps):
        return self.b.pc_take(end_ps)

    def status_log(self):
        return self.b.status_take()

    def counters(self):
        return runner.unpack_counters(self.b.status(), self.kalman)

    def model_cpu_s(self):
        """CPU seconds spent inside the model (all runs of this library so far)."""
        return self.b.lib.board_run_cpu_ns() / 1e9

    def model_cycles(self):
        """(rising edges evaluated, skipped ones) of this board so far."""
        lib, h = self.b.lib, self.b.h
        skipped = lib.board_skipped(h)
        return lib.board_evals(h) - skipped, skipped


def run_native(sc, skip=True):
    """Run scenario `sc` on the Verilated relay; return drive's raw outcome. `skip=False`
    evaluates every clock cycle instead of skipping those that provably change nothing but
    the UARTs' bit clocks (sim/verilator_board.cpp): the same outcome, slower."""
    lib = runner.native_board(sc.relay)
    board = NativeBoard(lib, sc.half_period_ps, sc.relay.pc_baud, skip)
    try:
        return run_sync(drive(_NativeIO(board, sc.relay.kalman), sc))
    finally:
        board.close()
