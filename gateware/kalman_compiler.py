"""Compiles a gateware.kalman_program Program into the datapath's microcode.

The datapath (gateware.kalman) runs one microinstruction per clock from a ROM. An instruction
either issues one MAC op into the 6-stage pipeline, or does one control step (start the CORDIC
or the divider, wait for one of them, present the result, branch). The compiler

* allocates the register file: calibration registers at CAL_BASE, rate-indexed constants at
  4-aligned addresses (the rate index is OR-ed into the low bits), constants, registers, then
  the counter step (the datapath writes it at the clock after it accepts a sample);
  the constants are the memory's initial contents;
* picks the operand multiplexer inputs the program needs (`a_kinds`, `b_kinds`, `shifts`);
* schedules: each op issues at the first clock at which its operands have been written (a
  result is written at issue + 5; A and B are read at issue, C at issue + 3, all from
  synchronous read ports), so independent ops follow each other every clock;
* drains the pipeline before `Output`, before a branch and at the end of each list, so that
  the timing is the same on both sides of a branch and the status is complete.

Pipeline (clock t = issue): t A, B addresses; t+1 operand multiplexers -> multiplier inputs;
t+2 product; t+3 product window (the shift), C address; t+4 C +- window + rounding bit;
t+4 also zero_if_degen (the degenerate flag read); t+5 saturate and write.
"""
import dataclasses
from dataclasses import dataclass

from amaranth.lib import data

from protocol.calibration import N_REGISTERS

from . import kalman_program as kp
from .cordic import CordicVectoringPair

__all__ = ["compile_program", "lower", "Compiled", "Instr", "instr_layout", "CTRL", "A_KINDS",
           "CAL_BASE", "ADDR_W", "PC_W", "SH_W", "STEP_KEY",
           "WRITE_STAGE"]

ADDR_W = 7
CAL_BASE = 0
WRITE_STAGE = 5                 # a result is written at issue + 5, readable from issue + 6
C_STAGE = 3                     # C is addressed at issue + 3
ZERO_STAGE = 4                  # the degenerate flag of a zero_if_degen op is read at issue + 4
CTRL = dict(next=0, idle=1, cwait=2, dwait=3, owait=4, jump=5, jdegen=6)
CIN = dict(none=0, first=1, go=2)     # CORDIC input: vector 0, vector 1 (starts)
DST = dict(none=0, mem=1, out=2, degen=3)
A_KINDS = ("mem", "conv", "div", "mag0", "ang0", "mag1", "ang1")
STEP_KEY = ("step",)            # the counter step: a register file word, written at accept
STEP_WRITE = 1                  # ... at idle + 1 (readable from the second slot after idle)
B_KINDS = ("mem", "scale")
PC_W = 8
# unit latencies, from the instruction slot that starts a unit to the clock its wait ends
# (gateware.cordic.CordicVectoringPair: accepted at slot + 1, valid latency() clocks later;
# gateware.divider.SerialDivider: started at slot + 1, done frac + 3 clocks later)
CORDIC_DONE = CordicVectoringPair.latency(kp.CORDIC_ITERATIONS) + 2
DIV_DONE = kp.DIV_FRAC + 4

SH_W = 4
# headroom of a Conv (18 bits signed) and a Scale (16 bits unsigned) in MUL_W-bit operands
CONV_LSB_MAX, SCALE_LSB_MAX = kp.MUL_W - 18, kp.MUL_W - 1 - 16
# a program larger than the seed widens its fields (Compiled.addr_w / pc_w / sh_w) up to these
MAX_ADDR_W, MAX_PC_W, MAX_SH_W = 8, 10, 5


def instr_layout(addr_w=ADDR_W, pc_w=PC_W, sh_w=SH_W):
    """The microinstruction of a program whose register file has 2**addr_w words, whose ROM
    has at most 2**pc_w words and which uses at most 2**sh_w product shifts."""
    return data.StructLayout({
        "issue": 1, "a_kind": 3, "a_addr": addr_w, "a_rate": 1, "raw": 6, "neg": 1,
        "b_kind": 1, "b_gyro": 1, "b_addr": addr_w, "b_rate": 1, "c_addr": addr_w, "c_rate": 1,
        "dst": 2, "dst_addr": addr_w, "sh": sh_w, "sh_dt": 1, "fine": 1, "w": 2, "sub": 1, "zd": 1,
        "ctrl": 3, "target": pc_w, "cin": 2, "dstart": 1,
    })


Instr = instr_layout()          # the seed program's (the smallest fields)


def _bits(n):
    return max(1, (n - 1).bit_length())


@dataclass
class Compiled:
    program: kp.Program
    addr: dict           # operand key -> register file address
    init: list           # register file contents at configuration
    code: list           # one dict of Instr fields per ROM word
    shifts: tuple        # product window shifts, indexed by Instr.sh
    fine: int            # Instr.fine adds this to the shift (in the accumulate stage; 0: none)
    a_kinds: tuple       # A multiplexer inputs used
    idle_pc: int
    dt_shift: bool       # some op's shift depends on the rate (a DtShift, DT_EXTRA not uniform)
    addr_w: int = ADDR_W     # register file address bits (2**addr_w words)
    pc_w: int = PC_W         # program counter bits
    sh_w: int = SH_W         # shift index bits
    conv_lsb: int = 0        # the A multiplexer's Conv input is Conv * 2**conv_lsb
    scale_lsb: int = 0       # the B multiplexer's Scale input is Scale * 2**scale_lsb

    @property
    def instr(self):
        return instr_layout(self.addr_w, self.pc_w, self.sh_w)

    def words(self):
        layout = self.instr
        return [layout.const(w).as_value().value for w in self.code]

    def sample_cycles(self, degenerate=False):
        """Clocks from the edge that accepts a sample until the datapath is idle again, the
        result taken as soon as it is valid: the schedule walked with the units' latencies
        (CORDIC_DONE clocks from a CORDIC start slot to its valid result, DIV_DONE from a
        divider start slot to its quotient). The relay's fit check uses the worst case."""
        pc, t, go, dstart = self.idle_pc + 1, 1, None, None
        while True:
            f = self.code[pc]
            if f.get("cin") == CIN["go"]:
                go = t
            if f.get("dstart"):
                dstart = t
            ctrl = f.get("ctrl", 0)
            if ctrl == CTRL["cwait"]:
                t = max(t, go + CORDIC_DONE)
            elif ctrl == CTRL["dwait"]:
                t = max(t, dstart + DIV_DONE)
            elif ctrl == CTRL["jump"]:
                return t
            if ctrl == CTRL["jdegen"] and degenerate:
                pc = f["target"]
            else:
                pc += 1
            t += 1

    def worst_sample_cycles(self):
        return max(self.sample_cycles(False), self.sample_cycles(True))


def _key(x):
    """Register-file key of an operand read through a memory port (None: not in memory)."""
    if isinstance(x, kp.Reg):
        return ("reg", x.name)
    if isinstance(x, (kp.Cal, kp.Scale)):
        return ("cal", x.addr)
    if isinstance(x, kp.Conv):
        return ("cal", x.offset)
    if isinstance(x, kp.Const):
        return ("const", x.value)
    if isinstance(x, kp.RateConst):
        return ("rate", x.values)
    if isinstance(x, kp.Abs):
        return _key(x.reg)
    if isinstance(x, kp.Step):
        return STEP_KEY
    return None


def _dst_key(d):
    if isinstance(d, kp.Reg):
        return ("reg", d.name)
    if isinstance(d, kp.Cal):
        return ("cal", d.addr)
    if isinstance(d, kp.Out):
        return ("out", d.index)
    if d is kp.DEGEN:
        return ("degen",)
    raise TypeError(f"not a destination: {d!r}")


def _walk(ops):
    for op in ops:
        if isinstance(op, kp.UnlessDegen):
            yield from _walk(op.ops)
        else:
            yield op


def _operands(op):
    if isinstance(op, kp.Mac):
        return (op.a, op.b, op.c)
    if isinstance(op, kp.CordicStart):
        return (op.x0, op.y0, op.x1, op.y1)
    if isinstance(op, kp.DivStart):
        return (op.num, op.den)
    return ()


def _allocate(program):
    keys = []
    for op in (*_walk(program.reset), *_walk(program.sample)):
        for k in [_key(x) for x in _operands(op)] + (
                [_dst_key(op.dst)] if isinstance(op, kp.Mac) else []):
            if k and k[0] in ("reg", "const", "rate", "step") and k not in keys:
                keys.append(k)
    addr = {}
    for a in range(N_REGISTERS):
        addr[("cal", a)] = CAL_BASE + a
    nxt = CAL_BASE + 16
    rate = [k for k in keys if k[0] == "rate"]
    words = 16 + 4 * len(rate) + len(keys) - len(rate)
    addr_w = max(ADDR_W, _bits(words))
    if addr_w > MAX_ADDR_W:
        raise ValueError(f"program {program.name}: {words} register file words, "
                         f"more than {1 << MAX_ADDR_W}")
    init = [0] * (1 << addr_w)
    for k in rate:
        addr[k] = nxt
        init[nxt:nxt + 4] = k[1]
        nxt += 4
    for kind in ("const", "reg", "step"):
        for k in keys:
            if k[0] == kind:
                addr[k] = nxt
                if kind == "const":
                    init[nxt] = k[1]
                nxt += 1
    lim = 1 << (kp.MUL_W - 1)
    for v in init:
        if not -lim <= v < lim:
            raise ValueError(f"constant {v} does not fit {kp.MUL_W} bits")
    return addr, init, addr_w


def _check(op):
    """Operand forms the datapath reads exactly as the model means them. A CORDIC magnitude
    is read with its guard bits (rnd(x, guard) is the rounded magnitude: exact for b = 1 and
    shift 0); a quotient is read as its magnitude, its sign applied by the accumulate adder
    (exact for shift 0)."""
    if isinstance(op.a, kp.CordicOut) and op.a.what == "mag":
        if op.b != kp.Const(1) or op.shift != 0:
            raise ValueError(f"CordicOut magnitude needs b = Const(1) and shift 0: {op!r}")
    if isinstance(op.a, kp.DivOut) and op.shift != 0:
        raise ValueError(f"DivOut needs shift 0: {op!r}")
    if isinstance(op.b, (kp.CordicOut, kp.DivOut)) or isinstance(op.c, (kp.CordicOut, kp.DivOut)):
        raise ValueError(f"CordicOut and DivOut are A operands only: {op!r}")


def _map_macs(ops, f):
    return tuple(kp.UnlessDegen(_map_macs(op.ops, f)) if isinstance(op, kp.UnlessDegen)
                 else f(op) if isinstance(op, kp.Mac) else op for op in ops)


def lower(program, conv_lsb=0, scale_lsb=0):
    """The program as the datapath runs it, with the same results: a CORDIC magnitude's op
    shifts by the guard; a DtShift with one DT_EXTRA for every rate becomes an int; an op
    reading a Conv (which the datapath reads as Conv * 2**conv_lsb) or a Scale (read as
    Scale * 2**scale_lsb) shifts by as much more; an op with a constant factor whose shift
    no other op uses is rescaled to the next shift in use (rnd(v * 2**k * x, s + k) =
    rnd(v * x, s)), so the product window has fewer inputs."""
    uniform = len(set(kp.DT_EXTRA)) == 1

    def base(op):
        _check(op)
        if isinstance(op.a, kp.CordicOut) and op.a.what == "mag":
            return dataclasses.replace(op, shift=kp.CORDIC_GUARD)
        if isinstance(op.shift, kp.DtShift) and uniform:
            op = dataclasses.replace(op, shift=op.shift.base + kp.DT_EXTRA[0])
        k = conv_lsb * isinstance(op.a, kp.Conv) + scale_lsb * isinstance(op.b, kp.Scale)
        if k:
            sh = op.shift
            op = dataclasses.replace(op, shift=kp.DtShift(sh.base + k) if isinstance(sh, kp.DtShift)
                                     else sh + k)
        return op

    reset, sample = _map_macs(program.reset, base), _map_macs(program.sample, base)

    def scalable(op):
        return (isinstance(op.shift, int) and not isinstance(op.a, kp.DivOut)
                and (isinstance(op.b, kp.Const) or isinstance(op.a, kp.Const)))

    macs = [op for op in (*_walk(reset), *_walk(sample)) if isinstance(op, kp.Mac)]
    fixed = {op.shift for op in macs if not scalable(op) and isinstance(op.shift, int)}
    lim = 1 << (kp.MUL_W - 1)

    def rescale(op):
        if not scalable(op) or op.shift in fixed:
            return op
        field = "b" if isinstance(op.b, kp.Const) else "a"
        v = getattr(op, field).value
        for sh in sorted(x for x in fixed if x > op.shift):
            w = v << (sh - op.shift)
            if -lim <= w < lim:
                return dataclasses.replace(op, **{field: kp.Const(w)}, shift=sh)
        return op

    return dataclasses.replace(program, reset=_map_macs(reset, rescale),
                               sample=_map_macs(sample, rescale))


def _shifts(program):
    s, dt = set(), False
    for op in (*_walk(program.reset), *_walk(program.sample)):
        if isinstance(op, kp.Mac):
            sh = op.shift
            dt |= isinstance(sh, kp.DtShift)
            s |= {sh.base, sh.base + 1} if isinstance(sh, kp.DtShift) else {sh}
    return tuple(sorted(s)), dt


def _split_shifts(shifts):
    """(coarse shifts, fine offset d): every shift is a coarse one or a coarse one + d, with
    the fewest coarse shifts (the window multiplexer's inputs; the accumulate stage picks
    the window or the window shifted by d). Greedy from the smallest, per d: optimal, as
    the shifts d apart form chains that need every other one."""
    best = (shifts, 0)
    for d in range(1, max(shifts, default=0) + 1):
        coarse, covered = [], set()
        for x in shifts:
            if x not in covered:
                coarse.append(x)
                covered |= {x, x + d}
        if len(coarse) < len(best[0]):
            best = (tuple(coarse), d)
    return best


class _Scheduler:
    def __init__(self, addr, shifts, fine=0):
        self.addr, self.shifts, self.fine = addr, shifts, fine
        self.code = []
        self.wr = {}             # destination key -> clock of its write
        self.cordic = "idle"     # idle | running | done (result held)
        self.go = self.dstart = -10

    def slot(self, t):
        while len(self.code) <= t:
            self.code.append({})
        return self.code[t]

    @property
    def t(self):
        return len(self.code)

    def ready(self, x, lead=0):
        """First clock at which operand x may be addressed `lead` clocks after issue."""
        k = _key(x)
        return self.wr.get(k, -10) + 1 - lead if k else 0

    def drain(self):
        return max([self.t] + [w + 1 for w in self.wr.values()])

    def mem(self, x, field, f):
        k = _key(x)
        if k is None:
            raise TypeError(f"{x!r} is not a register file operand")
        if k[0] == "rate":
            f[f"{field}_rate"] = 1
        f[f"{field}_addr"] = self.addr[k]

    def mac(self, op):
        ti = max(self.t, self.ready(op.a), self.ready(op.b), self.ready(op.c, C_STAGE))
        if op.zero_if_degen:            # the flag is read with C's sum, at issue + ZERO_STAGE
            ti = max(ti, self.wr.get(("degen",), -10) + 1 - ZERO_STAGE)
        f = self.slot(ti)
        f.update(issue=1, sub=int(op.sub), zd=int(op.zero_if_degen), w=kp.WIDTHS.index(op.width))
        a = op.a
        if isinstance(a, kp.Conv):
            f.update(a_kind=A_KINDS.index("conv"), raw=1 << a.channel, neg=int(a.negate))
            self.mem(a, "a", f)
        elif isinstance(a, kp.DivOut):
            f["a_kind"] = A_KINDS.index("div")
        elif isinstance(a, kp.CordicOut):
            if self.cordic != "done":
                raise ValueError("CordicOut read before CordicWait")
            f["a_kind"] = A_KINDS.index(f"{a.what}{a.lane}")
        else:
            self.mem(a, "a", f)
        if isinstance(op.b, kp.Scale):
            f.update(b_kind=1, b_gyro=int(op.b.gyro))
        self.mem(op.b, "b", f)
        self.mem(op.c, "c", f)
        sh = op.shift
        if isinstance(sh, kp.DtShift):
            f.update(sh=self.shifts.index(sh.base), sh_dt=1)
        else:
            fine = sh not in self.shifts
            f.update(sh=self.shifts.index(sh - self.fine if fine else sh), fine=int(fine))
        d = _dst_key(op.dst)
        if d[0] in ("reg", "cal"):
            f.update(dst=DST["mem"], dst_addr=self.addr[d])
        elif d[0] == "out":
            f.update(dst=DST["out"], dst_addr=d[1])
        else:
            f["dst"] = DST["degen"]
        self.wr[d] = ti + WRITE_STAGE

    def cordic_start(self, op):
        if self.cordic == "running":
            raise ValueError("CordicStart while the CORDIC runs: CordicWait first")
        for y in (op.y0, op.y1):
            if isinstance(y, kp.Abs):
                raise ValueError("Abs only on a CORDIC x input")
        s1 = max(self.t, self.ready(op.x0), self.ready(op.y0),
                 self.ready(op.x1) - 1, self.ready(op.y1) - 1)
        for s, x, y, cin in ((s1, op.x0, op.y0, "first"), (s1 + 1, op.x1, op.y1, "go")):
            f = self.slot(s)
            f["cin"] = CIN[cin]             # (an Abs x: the CORDIC takes |x| itself)
            self.mem(x, "a", f)
            self.mem(y, "b", f)
        self.go, self.cordic = s1 + 1, "running"

    def control(self, ctrl, at=None, **fields):
        s = max(self.t, at or 0)
        self.slot(s).update(ctrl=CTRL[ctrl], **fields)
        return s

    def run(self, ops):
        for op in ops:
            if isinstance(op, kp.Mac):
                self.mac(op)
            elif isinstance(op, kp.CordicStart):
                self.cordic_start(op)
            elif isinstance(op, kp.CordicWait):
                if self.cordic != "running":
                    raise ValueError("CordicWait without CordicStart")
                self.control("cwait", self.go + 2)
                self.cordic = "done"
            elif isinstance(op, kp.DivStart):
                s = max(self.t, self.ready(op.num), self.ready(op.den))
                f = self.slot(s)
                f["dstart"] = 1
                self.mem(op.num, "a", f)
                self.mem(op.den, "b", f)
                self.dstart = s
            elif isinstance(op, kp.DivWait):
                self.control("dwait", self.dstart + 2)
            elif isinstance(op, kp.Output):
                self.control("owait", self.drain())
            elif isinstance(op, kp.UnlessDegen):
                br = self.control("jdegen", self.drain())
                self.run(op.ops)
                end = self.drain()
                self.slot(end - 1)
                self.code[br]["target"] = end
            else:
                raise TypeError(f"not an op: {op!r}")


def _lowered(program):
    """The lowering with the smallest window multiplexer (coarse shifts x window bits, the
    fine offset widening the window): Conv and Scale placed higher in
    the multiplier's inputs (up to their headroom in MUL_W bits) move the conversions' shifts
    next to the others'. Returns (lowered program, coarse shifts, fine offset, conv_lsb,
    scale_lsb)."""
    best = None
    for k in range(CONV_LSB_MAX + SCALE_LSB_MAX + 1):
        kc = min(k, CONV_LSB_MAX)
        low = lower(program, kc, k - kc)
        shifts, dt = _shifts(low)
        # (a rate-dependent shift adds to the coarse index: no fine offset then)
        shifts, fine = (shifts, 0) if dt else _split_shifts(shifts)
        cost = len(shifts) * (kp.WINDOW_W + fine)      # the window multiplexer's inputs
        if best is None or cost < best[0]:
            best = (cost, low, shifts, fine, kc, k - kc)
    return best[1:]


def compile_program(program):
    source = program
    program, shifts, fine, conv_lsb, scale_lsb = _lowered(program)
    addr, init, addr_w = _allocate(program)
    sh_w = max(SH_W, _bits(len(shifts)))
    if sh_w > MAX_SH_W:
        raise ValueError(f"{len(shifts)} product shifts; the instruction holds {1 << MAX_SH_W}")
    s = _Scheduler(addr, shifts, fine)
    s.run(program.reset)
    idle = s.control("idle", s.drain())
    s.wr[STEP_KEY] = idle + STEP_WRITE
    s.run(program.sample)
    if s.cordic == "running":
        raise ValueError("the sample program ends with the CORDIC running")
    s.control("jump", s.drain(), target=idle)
    pc_w = max(PC_W, _bits(s.t))
    if pc_w > MAX_PC_W:
        raise ValueError(f"program {program.name}: {s.t} instructions, more than {1 << MAX_PC_W}")
    a_kinds = tuple(sorted({f.get("a_kind", 0) for f in s.code if f.get("issue")}))
    return Compiled(source, addr, init, s.code, shifts, fine, a_kinds, idle,
                    any(f.get("sh_dt") for f in s.code), addr_w, pc_w, sh_w, conv_lsb, scale_lsb)
