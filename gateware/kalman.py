"""Fixed-point Kalman datapath: pitch and roll from each decoded IMU sample.

A small microcoded machine: one 35 x 35 multiplier with a rounding, saturating accumulate stage
(dst = sat(C +- rnd(A * B, sh))), a register file in memory (block RAM / LUT-RAM: three read
ports, one write port), one CORDIC pair and one serial divider, run by a microcode ROM that
gateware.kalman_compiler generates from a gateware.kalman_program Program; the bit-exact
model (gateware.kalman_model) interprets the same Program. docs/kalman.md: formats, error
budget, schedule.
"""
from amaranth import Array, Cat, Const, Module, Mux, Signal, signed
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
from .kalman_compiler import A_KINDS, ADDR_W, CAL_BASE, CIN, CTRL, DST, STEP_KEY, compile_program
from .layouts import AttitudeResult, CalibWrite, ImuSample

__all__ = ["AttitudeResult", "CalibWrite", "KalmanDatapath", "SerialDivider"]



def ctl_layout(addr_w=ADDR_W, sh_w=4, n_sh=16):
    """What travels down the MAC pipeline with an issued op (stage k reads ctl[k])."""
    return data.StructLayout({
        "take": 1, "a_hot": len(A_KINDS), "neg": 1, "b_kind": 1, "b_gyro": 1,
        "cin": 2, "dstart": 1, "c_addr": addr_w, "sh": sh_w, "sub": 1, "w": 2, "zd": 1,
        "dst": 2, "dst_addr": addr_w, "sh_hot": n_sh, "fine": 1,
    })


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
        instruction; wait instructions hold the pc (and the ROM's output, by its read enable)
        until their condition."""
        rd = rom.read_port()
        c = self.compiled
        # the first clock after reset fetches word 0 (pc + 1): no op, no control step in it
        pc, fetched = Signal(c.pc_w, init=(1 << c.pc_w) - 1, name="pc"), st.fetched
        ins = Signal(c.instr)
        m.d.sync += fetched.eq(1)
        m.d.comb += ins.eq(rd.data)
        ctrl_is = {k: fetched & (ins.ctrl == v) for k, v in CTRL.items()}
        advance = (ctrl_is["next"] | ctrl_is["jdegen"] | (ctrl_is["idle"] & st.accept)
                   | (ctrl_is["cwait"] & cordic.o.valid) | (ctrl_is["dwait"] & div.done)
                   | (ctrl_is["owait"] & self.o.ready))
        jump = ctrl_is["jump"] | (ctrl_is["jdegen"] & st.degen)
        nxt, move = Signal(c.pc_w, name="nxt"), Signal(name="move")
        m.d.comb += [nxt.eq(Mux(jump, ins.target, pc + 1)), move.eq(advance | jump | ~fetched),
                     rd.addr.eq(nxt), rd.en.eq(move), cordic.o.ready.eq(ctrl_is["cwait"])]
        with m.If(move):
            m.d.sync += pc.eq(nxt)
        return ins, ctrl_is

    def _accept(self, m, ins, ctrl_is, st):
        """Idle: a calibration write (first), or a sample with its rate, sensitivity and
        counter step (the frame periods since the previous sample, 1..STEP_MAX)."""
        idle, cal = ctrl_is["idle"], self.calib
        m.d.comb += [cal.ready.eq(idle), self.i.ready.eq(idle & ~cal.valid),
                     st.accept.eq(self.i.valid & self.i.ready),
                     st.load_step.eq(st.accept if STEP_KEY in self.compiled.addr else 0),
                     st.cal_we.eq(idle & cal.valid & (cal.payload.addr < N_REGISTERS)),
                     self.busy.eq(~self.i.ready)]
        with m.If(st.cal_we):
            m.d.sync += st.calf.eq(1)
        p = self.i.payload
        d = Signal(15)
        m.d.comb += d.eq(p.counter - st.prev)
        with m.If(st.accept):
            m.d.sync += [st.smp.eq(p), st.rate.eq(self.rate), st.sens.eq(self.sensitivity),
                         st.prev.eq(p.counter), st.first.eq(0)]
        # into the register file through the sum's register, as a calibration write (_mac)
        m.d.comb += st.step.eq(Mux(st.first, 1, Mux((d == 0) | (d > kp.STEP_MAX), kp.STEP_MAX, d)))
        assert COUNTER_MODULO == 1 << 15

    def _issue(self, m, ins, st, rd_a, rd_b, div):
        """Stage 0: A and B addresses (the rate index OR-ed into rate-table addresses), the
        op's control word into the pipeline."""
        def addr(a, use_rate):
            return a | Mux(use_rate, st.rate, 0)
        dt_x = Array(Const(x, 1) for x in kp.DT_EXTRA)[st.rate]
        layout = ctl_layout(self.compiled.addr_w, self.compiled.sh_w, len(self.compiled.shifts))
        ctl = [Signal(layout, name=f"ctl{k}") for k in range(6)]
        m.d.comb += [rd_a.addr.eq(addr(ins.a_addr, ins.a_rate)),
                     rd_b.addr.eq(addr(ins.b_addr, ins.b_rate))]
        c0 = ctl[0]
        m.d.comb += c0.a_hot.eq(1 << ins.a_kind)
        m.d.comb += c0.sh_hot.eq(1 << c0.sh)
        m.d.comb += [c0.take.eq(ins.issue & st.fetched), c0.cin.eq(Mux(st.fetched, ins.cin, 0)),
                     c0.dstart.eq(ins.dstart & st.fetched), c0.c_addr.eq(addr(ins.c_addr, ins.c_rate)),
                     c0.sh.eq(ins.sh + (ins.sh_dt & dt_x) if self.compiled.dt_shift else ins.sh),
                     # a quotient is read as its magnitude; its sign flips the op's +-
                     c0.sub.eq(ins.sub ^ ((ins.a_kind == A_KINDS.index("div")) & div.negative))]
        m.d.comb += [c0[f].eq(ins[f]) for f in ("neg", "b_kind", "b_gyro",
                                                "w", "zd", "dst", "dst_addr", "fine")]
        m.d.sync += [ctl[k].eq(ctl[k - 1]) for k in range(1, 6)]
        # the raw channel of a conversion is picked here, off the stage 1 adder's path
        raw = 0
        for k, ch in enumerate(CHANNELS):
            raw = raw | (st.smp[ch] & ins.raw[k].replicate(10))
        m.d.sync += st.raw.eq(raw)
        return ctl

    def _operands(self, m, ctl, st, ra, rb, cordic, div):
        """Stage 1: the A and B multiplexers (only the inputs the program uses), the CORDIC's
        and the divider's inputs."""
        # +-(raw * 64 - off) in one adder: r - o - neg, inverted when neg (~(x - 1) = -x)
        r64, off, t = Signal(18, name="r64"), Signal(18, name="off"), Signal(18, name="conv_t")
        diff = Signal(signed(18), name="conv")
        m.d.comb += [r64.eq(st.raw << 6), off.eq(ra[:16]),
                     t.eq((Cat(~ctl.neg, r64) + Cat(~ctl.neg, ~off))[1:]),
                     diff.eq(t ^ ctl.neg.replicate(18))]
        sc = rb[:16]
        acc_default = Array(Const(x, 16) for x in kp.ACC_SCALE_DEFAULT)[st.sens]
        scale = Mux(sc == 0, Mux(ctl.b_gyro, kp.GYRO_SCALE_DEFAULT, acc_default), sc)
        q = cordic.o.payload
        # CORDIC magnitudes with their guard bits (the compiler adds the guard to the shift)
        src = dict(mem=ra, conv=diff << self.compiled.conv_lsb, div=div.quotient, mag0=q.raw0,
                   ang0=q.angle0, mag1=q.raw1, ang1=q.angle1)
        a = Signal(signed(kp.MUL_W))
        # AND-OR on the op's one-hot source (decoded at issue): fewer LUTs than a mux tree
        m.d.comb += a.eq(_one_hot_select(m, [(ctl.a_hot[k], src[A_KINDS[k]], f"a_{A_KINDS[k]}")
                                             for k in self.compiled.a_kinds], kp.MUL_W))
        m.d.sync += [st.ma.eq(a), st.mb.eq(Mux(ctl.b_kind, scale << self.compiled.scale_lsb, rb))]
        # the CORDIC takes x as |x| itself, so an Abs operand needs nothing here (no field):
        # |wrap(x)| = |wrap(|x|)|, the model's wrap to CORDIC_WIDTH then abs
        m.d.comb += [cordic.i.valid.eq(ctl.cin != CIN["none"]),
                     cordic.i.payload.x.eq(ra[:kp.CORDIC_WIDTH]), cordic.i.payload.y.eq(rb),
                     div.start.eq(ctl.dstart), div.num.eq(ra), div.den.eq(rb)]

    def _mac(self, m, ctl, st, rd_c):
        """Stages 2-5: product; its window (the shift) with the rounding bit; C +- window
        (the rounding bit as the carry in: c - (p + r) = c + ~p + ~r, one adder for both);
        saturation to the op's width. A zeroed result (zero_if_degen) and a calibration write
        (loaded at idle, written one clock later) enter at the sum's register, so that the
        write port, the output words and the flags all read one saturation."""
        w = kp.MUL_W
        prod = Signal(signed(2 * w), name="prod")
        m.d.sync += prod.eq(st.ma * st.mb)
        # stage 3: the window at the coarse shift, one bit wider per fine step, inverted for a
        # subtraction (c - (p + r) = c + ~p + ~r)
        ww, d = kp.WINDOW_W, self.compiled.fine
        sub3 = ctl[3].sub
        win_c, win = Signal(signed(ww + d), name="win_c"), Signal(signed(ww + d), name="win")
        rbit_c, rbit = Signal(name="rbit_c"), Signal(name="rbit")
        hot = [(ctl[3].sh_hot[idx], sh) for idx, sh in enumerate(self.compiled.shifts)]
        wacc = _one_hot_select(m, [(h, prod[sh:].as_signed(), f"win{sh}") for h, sh in hot], ww + d)
        racc = _one_hot_select(m, [(h, prod[sh - 1], None) for h, sh in hot if sh], 1)
        m.d.comb += [win_c.eq(wacc ^ sub3.replicate(ww + d)), rbit_c.eq(racc ^ sub3)]
        m.d.sync += [win.eq(win_c), rbit.eq(rbit_c)]
        m.d.comb += rd_c.addr.eq(ctl[3].c_addr)
        # stage 4: C + the window (or the window d bits further: the fine shift) + the
        # rounding bit (the carry in)
        c4, cal = ctl[4], self.calib.payload
        wsel, rsel = Signal(signed(ww), name="wsel"), Signal(name="rsel")
        if d:
            m.d.comb += [wsel.eq(Mux(c4.fine, win[d:d + ww], win[:ww])),
                         rsel.eq(Mux(c4.fine, win[d - 1], rbit))]
        else:
            m.d.comb += [wsel.eq(win), rsel.eq(rbit)]
        total, total_c = Signal(signed(w + 4), name="total"), Signal(signed(w + 4), name="total_c")
        # a two-operand add with the rounding bit on both LSBs ((2c + r) + (2w + r) = 2 (c + w
        # + r)): one carry chain whose multiplexers take C straight from the memory (a
        # three-operand sum maps to two LUTs a bit)
        tsum = Signal(signed(w + 5), name="tsum")
        m.d.comb += [tsum.eq(Cat(rsel, rd_c.data).as_signed() + Cat(rsel, wsel).as_signed()),
                     total_c.eq(tsum[1:])]
        zero = c4.take & c4.zd & st.degen       # no measurement: innovation 0, no saturation
        cw, load = len(cal.value), st.cal_we | st.load_step
        with m.If(zero | load):
            m.d.sync += total[cw:].eq(0)
        with m.Else():
            m.d.sync += total[cw:].eq(total_c[cw:])
        with m.If(zero):
            m.d.sync += total[:cw].eq(0)
        with m.Elif(load):
            m.d.sync += total[:cw].eq(Mux(st.cal_we, cal.value, st.step))
        with m.Else():
            m.d.sync += total[:cw].eq(total_c[:cw])
        # the width decoded at stage 4: one "sign from here up" flag per run of bits between
        # two widths
        widths = sorted(kp.WIDTHS)
        force = Signal(len(widths), name="force")       # force[j]: bits widths[j]-1 .. up
        width4 = Mux(load, kp.WIDTHS.index(w), c4.w)
        m.d.sync += [force[j].eq(Array(Const(int(wd <= widths[j]), 1) for wd in kp.WIDTHS)[width4])
                     for j in range(len(widths))]
        res, fits, sign = Signal(signed(w), name="res"), Signal(name="fits"), total[-1]
        # whether the sum fits its width: each run of bits between two widths is all sign, or
        # the op is wider than the run's lower width. The lowest run is tested on the adder's
        # output (its bits leave the carry chain early) and registered, the others on the
        # sum's register: all on the adder's output made the UP5K's critical path, all on the
        # sum's register cost LUTs (Abc copies the test into the result bits)
        def all_equal(t):         # (as XORs of neighbours: a shallow tree)
            return (t[:-1] ^ t[1:]) == 0
        top = len(widths) - 1
        bounds = [(widths[j], widths[j + 1] if j < top else len(total)) for j in range(len(widths))]
        fits_lo, fits_hi = Signal(name="fits_lo"), 1
        low = 1
        for j, (lo, hi) in enumerate(bounds):
            if j == 0:          # (lo - 1 .. hi - 1): this run, or an op wider than lo
                wider = ~Array(Const(int(wd <= lo), 1) for wd in kp.WIDTHS)[c4.w]
                low = low & (all_equal(total_c[lo - 1:hi]) | wider)
            else:
                fits_hi = fits_hi & (all_equal(total[lo - 1:hi]) | (~force[j] if j < top else 0))
        m.d.sync += fits_lo.eq(low | zero | load)
        m.d.comb += fits.eq(fits_lo & fits_hi)
        for i in range(w):
            runs = [j for j, wd in enumerate(widths) if i >= wd - 1]
            low_bit = Mux(fits, total[i], ~sign)
            if runs and widths[runs[-1]] == widths[-1]:
                m.d.comb += res[i].eq(sign)
            else:
                m.d.comb += res[i].eq(Mux(force[runs[-1]], sign, low_bit) if runs else low_bit)
        return res, ~fits

    def _write(self, m, ctl, res, ovf, st, wr, ctrl_is):
        """Stage 5: the result to the register file, an output word or the degenerate flag;
        between samples the write port takes calibration writes and the counter step (one
        clock after the idle clock that took them, their value through the sum's register)."""
        take, cal = ctl.take, self.calib.payload
        cal_wr, step_wr, cal_addr = Signal(name="cal_wr"), Signal(name="step_wr"), Signal(4, name="cal_addr")
        m.d.sync += [cal_wr.eq(st.cal_we), step_wr.eq(st.load_step), cal_addr.eq(cal.addr[:4])]
        step_addr = self.compiled.addr.get(STEP_KEY, 0)
        m.d.comb += [wr.en.eq((take & (ctl.dst == DST["mem"])) | cal_wr | step_wr),
                     wr.addr.eq(Mux(cal_wr, CAL_BASE + cal_addr, Mux(step_wr, step_addr, ctl.dst_addr))),
                     wr.data.eq(res)]
        with m.If(take & ovf):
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


def _one_hot_select(m, choices, width):
    """OR of value & hot over (hot, value, name) choices: a multiplexer on a one-hot select
    as AND-OR (fewer LUTs than a tree under Yosys's xc2vp mapping); a name gives the value its
    own signal."""
    acc = 0
    for hot, value, name in choices:
        if name:
            v = Signal(signed(width), name=name)
            m.d.comb += v.eq(value)
            value = v
        acc = acc | (value & hot.replicate(width))
    return acc


class _State:
    """The datapath's few flip-flop registers outside the register file."""

    def __init__(self, m):
        self.smp, self.raw = Signal(ImuSample, name="smp"), Signal(10, name="raw")
        self.rate, self.sens = Signal(2, name="rate"), Signal(2, name="sens")
        self.step, self.prev = Signal(8, name="step"), Signal(15, name="prev")
        self.first, self.load_step = Signal(init=1, name="first"), Signal(name="load_step")
        self.accept, self.cal_we, self.fetched = (Signal(name=n) for n in ("accept", "cal_we", "fetched"))
        self.degen, self.satf, self.calf = (Signal(name=n) for n in ("degen", "satf", "calf"))
        self.out = [Signal(signed(16), name=f"out{k}") for k in range(4)]
        self.ma, self.mb = Signal(signed(kp.MUL_W), name="ma"), Signal(signed(kp.MUL_W), name="mb")
