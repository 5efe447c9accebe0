"""Fixed-point Kalman datapath: pitch and roll from each decoded IMU sample.

A small microcoded machine: one 35 x 35 multiplier with a rounding, saturating accumulate stage
(dst = sat(C +- rnd(A * B, sh))), a register file in memory (block RAM / LUT-RAM: three read
ports, one write port), one CORDIC pair and one serial divider, run by a microcode ROM that
gateware.kalman_compiler generates from a gateware.kalman_program Program; the bit-exact
model (gateware.kalman_model) interprets the same Program. docs/kalman.md: formats, error
budget, schedule.
"""
from amaranth import Array, Const, Module, Mux, Signal, signed
from amaranth.lib import data, stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from protocol.attitude import (STATUS_CALIB_WRITTEN, STATUS_GAP, STATUS_PITCH_DEGENERATE,
                               STATUS_ROLL_DEGENERATE, STATUS_SATURATED)
from protocol.calibration import N_REGISTERS
from protocol import CHANNELS, COUNTER_MODULO

from . import kalman_program as kp
from .cordic import CordicVectoringPair
from .divider import SerialDivider
from .kalman_compiler import (A_KINDS, ADDR_W, CAL_BASE, CIN, CTRL, DST, PC_W, Instr,  # noqa: F401
                              compile_program)
from .layouts import AttitudeResult, CalibWrite, ImuSample

__all__ = ["AttitudeResult", "CalibWrite", "KalmanDatapath", "SerialDivider"]


def ctl_layout(addr_w=ADDR_W, sh_w=4):
    """What travels down the MAC pipeline with an issued op (stage k reads ctl[k])."""
    return data.StructLayout({
        "take": 1, "a_kind": 3, "neg": 1, "b_kind": 1, "b_gyro": 1, "cin": 2, "cabs": 1,
        "dstart": 1, "c_addr": addr_w, "sh": sh_w, "sub": 1, "dneg": 1, "w": 2, "zd": 1,
        "dst": 2, "dst_addr": addr_w,
    })


Ctl = ctl_layout()


class KalmanDatapath(wiring.Component):
    """Kalman pitch and roll per ImuSample, running `program` (gateware.kalman_program).

    Ports: `i` ImuSample stream in (ready while idle); `o` AttitudeResult stream out (valid
    held until taken; status bits of protocol.attitude); `calib` CalibWrite stream in (taken
    only between samples; addresses of protocol.calibration); `sensitivity`, `rate` the
    indices of the last configuration byte, taken with each sample (its default scales, its
    dt = counter step / rate); `busy`.
    """

    def __init__(self, program=kp.SEED, *, cordic_iterations=kp.CORDIC_ITERATIONS):
        if cordic_iterations != kp.CORDIC_ITERATIONS:
            raise ValueError(f"the model is built for {kp.CORDIC_ITERATIONS} CORDIC iterations")
        self.compiled = compile_program(program)
        super().__init__({
            "i": In(stream.Signature(ImuSample)),
            "o": Out(stream.Signature(AttitudeResult)),
            "calib": In(stream.Signature(CalibWrite)),
            "sensitivity": In(2),
            "rate": In(2),
            "busy": Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        c = self.compiled
        m.submodules.rom = rom = Memory(shape=c.instr.size, depth=len(c.code), init=c.words())
        m.submodules.rf = rf = Memory(shape=signed(kp.MUL_W), depth=1 << c.addr_w, init=c.init)
        m.submodules.cordic = cordic = CordicVectoringPair(
            width=kp.CORDIC_WIDTH, iterations=kp.CORDIC_ITERATIONS, guard=kp.CORDIC_GUARD,
            angle_bits=kp.ANGLE_FRAC)
        m.submodules.div = div = SerialDivider(kp.DIV_FRAC, kp.MUL_W)
        rd_a, rd_b, rd_c, wr = rf.read_port(), rf.read_port(), rf.read_port(), rf.write_port()
        st = _State(m)
        ins, ctrl_is = self._sequencer(m, rom, st, cordic, div)
        self._accept(m, ins, ctrl_is, st)
        ctl = self._issue(m, ins, st, rd_a, rd_b, div)
        self._operands(m, ctl[1], st, rd_a.data, rd_b.data, cordic, div)
        res, ovf = self._mac(m, ctl, st, rd_c)
        self._write(m, ctl[5], res, ovf, st, wr, ctrl_is)
        self._output(m, ctrl_is, st)
        return m

    def _sequencer(self, m, rom, st, cordic, div):
        """The program counter: the ROM is read at the next pc, so its word is the current
        instruction; wait instructions hold the pc until their condition."""
        rd = rom.read_port()
        c = self.compiled
        pc, fetched = Signal(c.pc_w), st.fetched
        ins = Signal(c.instr)
        m.d.sync += fetched.eq(1)
        # the first clock after reset fetches word 0: no op, no control step in it
        m.d.comb += ins.eq(rd.data)
        ctrl_is = {k: fetched & (ins.ctrl == v) for k, v in CTRL.items()}
        advance = (ctrl_is["next"] | ctrl_is["jdegen"] | (ctrl_is["idle"] & st.accept)
                   | (ctrl_is["cwait"] & cordic.o.valid) | (ctrl_is["dwait"] & div.done)
                   | (ctrl_is["owait"] & self.o.ready))
        jump = ctrl_is["jump"] | (ctrl_is["jdegen"] & st.degen)
        nxt = Signal(c.pc_w)
        m.d.comb += [nxt.eq(Mux(jump, ins.target, Mux(advance, pc + 1, pc))), rd.addr.eq(nxt),
                     cordic.o.ready.eq(ctrl_is["cwait"])]
        m.d.sync += pc.eq(nxt)
        return ins, ctrl_is

    def _accept(self, m, ins, ctrl_is, st):
        """Idle: a calibration write (first), or a sample with its rate, sensitivity and
        counter step (the frame periods since the previous sample, 1..STEP_MAX)."""
        idle, cal = ctrl_is["idle"], self.calib
        m.d.comb += [cal.ready.eq(idle), self.i.ready.eq(idle & ~cal.valid),
                     st.accept.eq(self.i.valid & self.i.ready),
                     st.cal_we.eq(idle & cal.valid & (cal.payload.addr < N_REGISTERS)),
                     self.busy.eq(~self.i.ready)]
        with m.If(st.cal_we):
            m.d.sync += st.calf.eq(1)
        p = self.i.payload
        d = Signal(15)
        m.d.comb += d.eq(p.counter - st.prev)
        with m.If(st.accept):
            big = (d == 0) | (d > kp.STEP_MAX)
            m.d.sync += [st.smp.eq(p), st.rate.eq(self.rate), st.sens.eq(self.sensitivity),
                         st.prev.eq(p.counter), st.first.eq(0),
                         st.step.eq(Mux(st.first, 1, Mux(big, kp.STEP_MAX, d)))]
        assert COUNTER_MODULO == 1 << 15

    def _issue(self, m, ins, st, rd_a, rd_b, div):
        """Stage 0: A and B addresses (the rate index OR-ed into rate-table addresses), the
        op's control word into the pipeline."""
        def addr(a, use_rate):
            return a | Mux(use_rate, st.rate, 0)
        dt_x = Array(Const(x, 1) for x in kp.DT_EXTRA)[st.rate]
        layout = ctl_layout(self.compiled.addr_w, self.compiled.sh_w)
        ctl = [Signal(layout, name=f"ctl{k}") for k in range(6)]
        m.d.comb += [rd_a.addr.eq(addr(ins.a_addr, ins.a_rate)),
                     rd_b.addr.eq(addr(ins.b_addr, ins.b_rate))]
        c0 = ctl[0]
        m.d.comb += [c0.take.eq(ins.issue & st.fetched), c0.cin.eq(Mux(st.fetched, ins.cin, 0)),
                     c0.dstart.eq(ins.dstart & st.fetched), c0.c_addr.eq(addr(ins.c_addr, ins.c_rate)),
                     c0.sh.eq(ins.sh + (ins.sh_dt & dt_x) if self.compiled.dt_shift else ins.sh),
                     # a quotient is read as its magnitude; its sign flips the op's +-
                     c0.dneg.eq((ins.a_kind == A_KINDS.index("div")) & div.negative)]
        m.d.comb += [c0[f].eq(ins[f]) for f in ("a_kind", "neg", "b_kind", "b_gyro", "cabs", "sub",
                                                "w", "zd", "dst", "dst_addr")]
        m.d.sync += [ctl[k].eq(ctl[k - 1]) for k in range(1, 6)]
        # the raw channel of a conversion is picked here, off the stage 1 adder's path
        m.d.sync += st.raw.eq(Array(st.smp[ch] for ch in CHANNELS)[ins.raw])
        return ctl

    def _operands(self, m, ctl, st, ra, rb, cordic, div):
        """Stage 1: the A and B multiplexers (only the inputs the program uses), the CORDIC's
        and the divider's inputs."""
        r64, off = Signal(16), ra[:16]
        diff = Signal(signed(18))
        m.d.comb += [r64.eq(st.raw << 6), diff.eq(Mux(ctl.neg, off - r64, r64 - off))]
        sc = rb[:16]
        acc_default = Array(Const(x, 16) for x in kp.ACC_SCALE_DEFAULT)[st.sens]
        scale = Mux(sc == 0, Mux(ctl.b_gyro, kp.GYRO_SCALE_DEFAULT, acc_default), sc)
        q = cordic.o.payload
        # CORDIC magnitudes with their guard bits (the compiler adds the guard to the shift)
        src = dict(mem=ra, conv=diff, step=st.step, div=div.quotient, mag0=q.raw0,
                   ang0=q.angle0, mag1=q.raw1, ang1=q.angle1)
        a = Signal(signed(kp.MUL_W))
        used = self.compiled.a_kinds
        m.d.comb += a.eq(_mux_tree(ctl.a_kind, [A_KINDS[k if k in used else used[0]]
                                                for k in range(len(A_KINDS))], src.get))
        m.d.sync += [st.ma.eq(a), st.mb.eq(Mux(ctl.b_kind, scale, rb))]
        # the CORDIC takes x as |x| itself, so an Abs operand (ctl.cabs) needs nothing here:
        # |wrap(x)| = |wrap(|x|)|, the model's wrap to CORDIC_WIDTH then abs
        m.d.comb += [cordic.i.valid.eq(ctl.cin != CIN["none"]),
                     cordic.i.payload.x.eq(ra[:kp.CORDIC_WIDTH]), cordic.i.payload.y.eq(rb),
                     div.start.eq(ctl.dstart), div.num.eq(ra), div.den.eq(rb)]

    def _mac(self, m, ctl, st, rd_c):
        """Stages 2-5: product; its window (the shift) with the rounding bit; C +- window
        (the rounding bit as the carry in: c - (p + r) = c + ~p + ~r, one adder for both);
        saturation to the op's width."""
        w = kp.MUL_W
        prod = Signal(signed(2 * w))
        m.d.sync += prod.eq(st.ma * st.mb)
        ww = kp.WINDOW_W
        win_c, rbit_c, win, rbit = Signal(signed(ww)), Signal(), Signal(signed(ww)), Signal()
        with m.Switch(ctl[3].sh):
            for idx, sh in enumerate(self.compiled.shifts):
                with m.Case(idx):
                    m.d.comb += [win_c.eq(prod[sh:].as_signed()),
                                 rbit_c.eq(prod[sh - 1] if sh else 0)]
        m.d.sync += [win.eq(win_c), rbit.eq(rbit_c)]
        m.d.comb += rd_c.addr.eq(ctl[3].c_addr)
        total, sub = Signal(signed(w + 4)), ctl[4].sub ^ ctl[4].dneg
        m.d.sync += total.eq(rd_c.data + Mux(sub, ~win, win) + (rbit ^ sub))
        # saturation to the op's width, bit by bit: the bits from width - 1 up are the sign
        # (fitting or not), the others the sum's bit when it fits, else the sign's complement
        res, ovf, fits, sign = Signal(signed(w)), Signal(), Signal(), total[-1]
        with m.Switch(ctl[5].w):
            for idx, width in enumerate(kp.WIDTHS):
                with m.Case(idx):
                    top = total[width - 1:]
                    m.d.comb += fits.eq((top == 0) | (top == (1 << len(top)) - 1))
        m.d.comb += ovf.eq(~fits)
        for i in range(w):
            high = [i >= width - 1 for width in kp.WIDTHS]
            low_bit = Mux(fits, total[i], ~sign)
            if not any(high):
                m.d.comb += res[i].eq(low_bit)
            else:
                m.d.comb += res[i].eq(Mux(Array(Const(h, 1) for h in high)[ctl[5].w], sign, low_bit))
        return res, ovf

    def _write(self, m, ctl, res, ovf, st, wr, ctrl_is):
        """Stage 5: the result to the register file, an output word or the degenerate flag;
        between samples the register file's write port takes calibration writes."""
        take = ctl.take
        zero = ctl.zd & st.degen                # no measurement: innovation 0, no saturation
        cal = self.calib.payload
        m.d.comb += [wr.en.eq((take & (ctl.dst == DST["mem"])) | st.cal_we),
                     wr.addr.eq(Mux(st.cal_we, CAL_BASE + cal.addr[:4], ctl.dst_addr)),
                     wr.data.eq(Mux(st.cal_we, cal.value, Mux(zero, 0, res)))]
        with m.If(take & ovf & ~zero):
            m.d.sync += st.satf.eq(1)
        with m.If(take & (ctl.dst == DST["out"])):
            m.d.sync += Array(st.out)[ctl.dst_addr[:2]].eq(res)
        with m.If(take & (ctl.dst == DST["degen"])):
            m.d.sync += st.degen.eq(res[-1])

    def _output(self, m, ctrl_is, st):
        o = self.o.payload
        m.d.comb += [
            self.o.valid.eq(ctrl_is["owait"]),
            o.counter.eq(st.smp.counter),
            o.pitch.eq(st.out[0]), o.roll.eq(st.out[1]),
            o.pitch_bias.eq(st.out[2]), o.roll_bias.eq(st.out[3]),
            o.status.eq(Mux(st.degen, STATUS_PITCH_DEGENERATE | STATUS_ROLL_DEGENERATE, 0)
                        | Mux(st.smp.gap, STATUS_GAP, 0) | Mux(st.satf, STATUS_SATURATED, 0)
                        | Mux(st.calf, STATUS_CALIB_WRITTEN, 0) | self.compiled.program.status),
        ]
        with m.If(self.o.valid & self.o.ready):
            m.d.sync += [st.satf.eq(0), st.calf.eq(0)]


def _mux_tree(sel, keys, value):
    """value(keys[sel]) as a binary tree of 2:1 multiplexers on the bits of sel (maps to
    fewer LUTs than a parallel case on xc2vp); subtrees with equal keys fold away."""
    level = [(k,) for k in keys]
    for i in range(len(sel)):
        if len(level) == 1:
            break
        level = [a if a == b else (i, a, b) for a, b in zip(level[::2], level[1::2])]

    def build(node):
        return value(node[0]) if len(node) == 1 else Mux(sel[node[0]], build(node[2]), build(node[1]))
    return build(level[0])


class _State:
    """The datapath's few flip-flop registers outside the register file."""

    def __init__(self, m):
        self.smp, self.raw = Signal(ImuSample), Signal(10)
        self.rate, self.sens = Signal(2), Signal(2)
        self.step, self.prev, self.first = Signal(8), Signal(15), Signal(init=1)
        self.accept, self.cal_we, self.fetched = Signal(), Signal(), Signal()
        self.degen, self.satf, self.calf = Signal(), Signal(), Signal()
        self.out = [Signal(signed(16), name=f"out{k}") for k in range(4)]
        self.ma, self.mb = Signal(signed(kp.MUL_W)), Signal(signed(kp.MUL_W))
