"""`imu_relay`: the board's gateware top, between the Atomic IMU, the PC and the user.

    imu_rx --> UARTReceiver --(good bytes)--> FIFO (fifo_depth) --> UARTTransmitter --> pc_tx
                                  |
                                  +--> Framer (observer: frames, counters)

    pc_rx  --> UARTReceiver --(good bytes)--> FIFO (cmd_fifo_depth) --+
                                                                  +--> arbiter --> UARTTransmitter --> imu_tx
    sw, btn --> ConfigButton (one 0x10|sw per press) -------------+

`config` is a gateware.config.RelayConfig (every option, validated). With `kalman` the framer's samples also feed the fixed-point Kalman datapath, whose
attitude frames join the PC stream between IMU frames (FrameBoundaryMerge); calibration
commands on pc_rx write its registers, and ConfigTracker follows the range and rate sent
to the IMU:

    Framer --> KalmanDatapath --> AttitudeSerializer --+
    FIFO ---------------------------------------------+--> FrameBoundaryMerge --> pc_tx
    pc_rx bytes --> CalibCommand --> KalmanDatapath.calib
    bytes to imu_tx --> ConfigTracker --> KalmanDatapath.sensitivity, .rate

With `status` (--status) the relay's counters (the `status` port) go to the PC as status
frames (protocol/status.py), every `status_period_s` and once per request byte
(STATUS_REQUEST on pc_rx, which is not forwarded to the IMU), merged in between IMU frames
after any attitude frame:

    status port --> StatusSerializer --+
    PC stream (FIFO or attitude merge) +--> FrameBoundaryMerge (waits, never drops) --> pc_tx

A status frame needs a gap between IMU frames: the end of a good frame, or an IMU line idle
for IDLE_BYTES byte times (so a dead or unplugged IMU still reports).

Forwarding is byte-level cut-through: a byte enters the PC FIFO at the middle of its
stop bit, when the receiver has sampled it, and the PC transmitter starts it at its
next bit tick (at most one PC bit later). Nothing waits for a whole IMU frame.
"""
from amaranth import Cat, Module, Mux, Signal
from amaranth.lib import fifo, wiring
from amaranth.lib.wiring import In, Out

from .config import RelayConfig
from .config_button import ConfigButton
from .framer import Framer
from .layouts import RelayStatus
from .lib import saturating_increment
from .uart import UARTReceiver, UARTTransmitter

__all__ = ["IMURelay"]

COUNTER_WIDTH = 16
IDLE_BYTES = 4          # IMU byte times without a byte: the status merge sees a gap


def _sat_inc(m, counter, cond):
    with m.If(cond):
        saturating_increment(m, counter)


class IMURelay(wiring.Component):
    """Relay between the IMU's UART and the PC's, plus the configuration button.

    Ports (all logical levels; board wrappers invert active-low pins):
      clk, rst  the default `sync` domain; rst is active-high and synchronous.
      imu_rx    from the IMU's TX.        imu_tx   to the IMU's RX.
      pc_rx     from the PC.              pc_tx    to the PC.
      sw[3:0]   switches, 1 = on: sw[3:2] sensitivity, sw[1:0] rate (thesis table 3).
      btn       raw configure button, 1 = pressed (bouncy, asynchronous).
      led[7:0]  status:
                  led[0]    toggles on every good IMU frame (framer)
                  led[1]    toggles on every button press (one config byte each)
                  led[2]    sticky: an IMU byte was lost because the PC FIFO was full
                  led[3]    sticky: PC-side trouble: framing error or break on pc_rx,
                            or a PC byte lost because the IMU-bound FIFO was full
                  led[7:4]  IMU receive errors (framing errors and breaks), saturating
                            at 15
    Behaviour:
      * Every byte received on imu_rx without error goes out on pc_tx unchanged and in
        order. With the IMU's baud at most the PC's nothing is lost at full line load
        (the PC transmitter's rate is rounded up, never slow); with a faster IMU the
        FIFO absorbs bursts and what does not fit is counted in `imu_overflows`.
      * Every good byte received on pc_rx goes out on imu_tx, in order.
      * Each debounced button press sends one `0x10 | sw` on imu_tx, between whole
        bytes of the PC stream (the arbiter works on bytes; a config byte waiting
        has priority at the next byte boundary).
      * Bytes with a framing error and break payloads are not forwarded; they are
        counted (`imu_errors`, `pc_errors`).
    Internal counters (16-bit, saturating; readable in simulation): imu_errors,
    imu_overflows, pc_errors, pc_overflows, imu_bytes (forwarded to the PC FIFO);
    and those of `framer`, `config_button` and the UART receivers.
    """

    imu_rx: In(1, init=1)
    imu_tx: Out(1, init=1)
    pc_rx: In(1, init=1)
    pc_tx: Out(1, init=1)
    sw: In(4)
    btn: In(1)
    led: Out(8)
    status: Out(RelayStatus)

    def __init__(self, config=None):
        if config is None:
            config = RelayConfig()
        if not isinstance(config, RelayConfig):
            raise TypeError(f"IMURelay takes a gateware.config.RelayConfig, not {config!r}")
        self.config = config            # validated by its constructor: nothing to check here
        clk_freq, imu_baud, pc_baud = config.clk_freq, config.imu_baud, config.pc_baud

        self.imu_uart_rx = UARTReceiver(clk_freq, imu_baud)
        self.imu_uart_tx = UARTTransmitter(clk_freq, imu_baud)
        self.pc_uart_rx = UARTReceiver(clk_freq, pc_baud)
        self.pc_uart_tx = UARTTransmitter(clk_freq, pc_baud)
        self.fifo = fifo.SyncFIFOBuffered(width=8, depth=config.fifo_depth)
        self.cmd_fifo = fifo.SyncFIFOBuffered(width=8, depth=config.cmd_fifo_depth)
        self.framer = Framer()
        self.config_button = ConfigButton(clk_freq, config.debounce_ms)
        self.kalman = None
        if config.kalman:
            from .attitude_tx import AttitudeSerializer
            from .calib_command import CalibCommand
            from .config_tracker import ConfigTracker
            from .kalman import KalmanDatapath
            from .kalman_program import program_named
            from .pc_merge import FrameBoundaryMerge
            self.kalman = KalmanDatapath(program_named(config.kalman_program))
            self.att_tx = AttitudeSerializer()
            self.calib_command = CalibCommand()
            self.config_tracker = ConfigTracker()
            self.pc_merge = FrameBoundaryMerge()
        if config.status:
            from protocol.status import STATUS_LEN
            from .pc_merge import FrameBoundaryMerge
            from .status_tx import StatusSerializer
            self.status_tx = StatusSerializer()
            self.status_merge = FrameBoundaryMerge(STATUS_LEN, drop=False)

        self.imu_errors = Signal(COUNTER_WIDTH)
        self.imu_breaks = Signal(COUNTER_WIDTH)      # imu_errors split for the status port
        self.imu_framing = Signal(COUNTER_WIDTH)
        self.imu_overflows = Signal(COUNTER_WIDTH)
        self.imu_bytes = Signal(COUNTER_WIDTH)
        self.pc_errors = Signal(COUNTER_WIDTH)
        self.pc_overflows = Signal(COUNTER_WIDTH)
        self.status_request = Signal()      # a good STATUS_REQUEST byte on pc_rx this clock
        super().__init__()

    def _receive_into(self, m, rx, buf, errors, overflows, breaks=None, framing=None,
                      keep=None):
        """Good bytes from `rx` into `buf` (those `keep` allows); count errors and bytes that
        do not fit."""
        byte = rx.o.payload
        bad = byte.framing_error | byte.brk
        write = rx.o.valid & ~bad
        if keep is not None:
            write = write & keep
        m.d.comb += [rx.o.ready.eq(1),
                     buf.w_data.eq(byte.data),
                     buf.w_en.eq(write)]
        _sat_inc(m, errors, rx.o.valid & bad)
        if breaks is not None:
            _sat_inc(m, breaks, rx.o.valid & byte.brk)
            _sat_inc(m, framing, rx.o.valid & byte.framing_error & ~byte.brk)
        _sat_inc(m, overflows, write & ~buf.w_rdy)
        return write & buf.w_rdy

    def elaborate(self, platform):
        m = Module()
        names = ["imu_uart_rx", "imu_uart_tx", "pc_uart_rx", "pc_uart_tx", "fifo", "cmd_fifo",
                 "framer", "config_button"]
        if self.kalman is not None:
            names += ["kalman", "att_tx", "calib_command", "config_tracker", "pc_merge"]
        if self.config.status:
            names += ["status_tx", "status_merge"]
        for name in names:
            m.submodules[name] = getattr(self, name)

        # IMU -> PC
        m.d.comb += self.imu_uart_rx.rx.eq(self.imu_rx)
        stored = self._receive_into(m, self.imu_uart_rx, self.fifo, self.imu_errors,
                                    self.imu_overflows, self.imu_breaks, self.imu_framing)
        _sat_inc(m, self.imu_bytes, stored)
        m.d.comb += [self.framer.i.valid.eq(stored),
                     self.framer.i.payload.eq(self.fifo.w_data)]
        # a frame ends when the framer offers it: the rising edge of its valid, one clock
        # after the last byte was stored (later handshakes would come mid-frame)
        frame_end = None
        if self.kalman is not None or self.config.status:
            offered = Signal()
            m.d.sync += offered.eq(self.framer.o.valid)
            frame_end = self.framer.o.valid & ~offered
        if self.kalman is None:
            m.d.comb += self.framer.o.ready.eq(1)
            pc_stream = self.fifo.r_stream
        else:
            pc_stream = self._attitude_path(m, stored, frame_end)
        if self.config.status:
            pc_stream = self._status_path(m, stored, frame_end, pc_stream)
        wiring.connect(m, pc_stream, self.pc_uart_tx.i)
        m.d.comb += self.pc_tx.eq(self.pc_uart_tx.tx)

        # PC -> IMU, with the button's config bytes arbitrated in at byte boundaries
        m.d.comb += self.pc_uart_rx.rx.eq(self.pc_rx)
        keep = None
        if self.config.status:
            from protocol.status import STATUS_REQUEST
            rxo = self.pc_uart_rx.o
            m.d.comb += self.status_request.eq(
                rxo.valid & ~rxo.payload.framing_error & ~rxo.payload.brk
                & (rxo.payload.data == STATUS_REQUEST))
            keep = ~self.status_request
        self._receive_into(m, self.pc_uart_rx, self.cmd_fifo, self.pc_errors,
                           self.pc_overflows, keep=keep)
        m.d.comb += [self.config_button.sw.eq(self.sw),
                     self.config_button.btn.eq(self.btn)]
        cfg, cmd, tx = self.config_button.o, self.cmd_fifo.r_stream, self.imu_uart_tx.i
        # a byte offered and not yet taken keeps its source, so the payload is stable
        held = Signal()
        held_cfg = Signal()
        take_cfg = Mux(held, held_cfg, cfg.valid)
        m.d.sync += [held.eq(tx.valid & ~tx.ready), held_cfg.eq(take_cfg)]
        m.d.comb += [tx.valid.eq(Mux(take_cfg, cfg.valid, cmd.valid)),
                     tx.payload.eq(Mux(take_cfg, cfg.payload, cmd.payload)),
                     cfg.ready.eq(take_cfg & tx.ready),
                     cmd.ready.eq(~take_cfg & tx.ready),
                     self.imu_tx.eq(self.imu_uart_tx.tx)]
        if self.kalman is not None:
            track = self.config_tracker.i
            m.d.comb += [track.valid.eq(tx.valid & tx.ready), track.payload.eq(tx.payload),
                         self.kalman.sensitivity.eq(self.config_tracker.sensitivity),
                         self.kalman.rate.eq(self.config_tracker.rate)]

        self._status(m)
        # status LEDs; the counters saturate, so "!= 0" is sticky until reset
        m.d.comb += self.led.eq(Cat(
            self.framer.good_frames[0],
            self.config_button.presses[0],
            self.imu_overflows != 0,
            (self.pc_errors != 0) | (self.pc_overflows != 0),
            Mux(self.imu_errors > 15, 15, self.imu_errors[:4]),
        ))
        return m

    def _status(self, m):
        """The counters on the `status` port (gateware.layouts.RelayStatus)."""
        st, fr = self.status, self.framer
        m.d.comb += [
            st.imu_framing_errors.eq(self.imu_framing),
            st.imu_breaks.eq(self.imu_breaks),
            st.imu_overruns.eq(self.imu_uart_rx.overruns),
            st.framer_good.eq(fr.good_frames), st.framer_bad.eq(fr.bad_frames),
            st.framer_missing.eq(fr.missing), st.framer_resyncs.eq(fr.resyncs),
            st.fifo_lost.eq(self.imu_overflows),
            st.pc_errors.eq(self.pc_errors), st.pc_lost.eq(self.pc_overflows),
        ]
        if self.kalman is not None:
            m.d.comb += [st.att_sent.eq(self.pc_merge.att_sent),
                         st.att_dropped.eq(self.pc_merge.att_dropped)]

    def _status_path(self, m, stored, frame_end, pc_stream):
        """Status frames on request and every status_period_s, merged after `pc_stream`."""
        cfg, ser, merge = self.config, self.status_tx, self.status_merge
        tick = Signal()
        period = round(cfg.status_period_s * cfg.clk_freq)
        if period:
            timer = Signal(range(period))
            m.d.sync += timer.eq(Mux(timer == period - 1, 0, timer + 1))
            m.d.comb += tick.eq(timer == period - 1)
        m.d.comb += [ser.request.eq(tick | self.status_request), ser.counters.eq(self.status)]
        wiring.connect(m, ser.o, merge.att)
        wiring.connect(m, pc_stream, merge.imu)
        # idle IMU line: a gap after IDLE_BYTES byte times without a byte
        idle_max = round(IDLE_BYTES * 10 * cfg.clk_freq / cfg.imu_baud)
        idle = Signal(range(idle_max + 1))
        with m.If(stored):
            m.d.sync += idle.eq(0)
        with m.Elif(idle != idle_max):
            m.d.sync += idle.eq(idle + 1)
        # (not while a byte is stored: the merge would take the idle over the byte)
        m.d.comb += [merge.frame_end.eq(frame_end | ((idle == idle_max) & ~stored)),
                     merge.imu_byte.eq(stored)]
        return merge.o

    def _attitude_path(self, m, stored, frame_end):
        """Framer -> Kalman -> attitude frames, merged with the FIFO's bytes for the PC."""
        wiring.connect(m, self.framer.o, self.kalman.i)
        wiring.connect(m, self.kalman.o, self.att_tx.i)
        wiring.connect(m, self.att_tx.o, self.pc_merge.att)
        wiring.connect(m, self.fifo.r_stream, self.pc_merge.imu)
        m.d.comb += [self.pc_merge.frame_end.eq(frame_end),
                     self.pc_merge.imu_byte.eq(stored)]
        rx, cmd = self.pc_uart_rx.o, self.calib_command.i
        m.d.comb += [cmd.valid.eq(rx.valid & rx.ready), cmd.payload.eq(rx.payload)]
        wiring.connect(m, self.calib_command.o, self.kalman.calib)
        return self.pc_merge.o
