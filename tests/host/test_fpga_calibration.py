"""`host calibrate --send`: against the simulated board (the --kalman relay in the Amaranth
simulator behind a pyserial-like port, the IMU streaming), and its failures as one line."""
import subprocess
import sys
from pathlib import Path

import pytest
from amaranth.sim import Simulator

from gateware.config import RelayConfig
from gateware.relay import IMURelay
from host.calibration import Calibration
from host.fpga_calibration import NoAcknowledgement, register_values, send_calibration
from protocol import encode_frame
from protocol.calibration import REG, encode_calibration
from sim.testbench import LineMonitor, drive_line, line_transitions

ROOT = Path(__file__).resolve().parents[2]
CLK, BAUD, RATE = 1_000_000, 62_500, 150
CPB = CLK / BAUD
PERIOD = int(CLK / RATE)


class SimBoardPort:
    """The --kalman relay, an IMU sending a frame every 1/RATE s; write() goes to pc_rx,
    reads return what pc_tx sent. Each `in_waiting` runs the board for `step` s."""
    name = "sim-board"

    def __init__(self, step=0.002):
        self.dut = IMURelay(RelayConfig(clk_freq=CLK, imu_baud=BAUD, pc_baud=BAUD,
                                        debounce_ms=0.1, kalman=True, max_frame_rate=RATE))
        self.mon = LineMonitor(self.dut.pc_tx)
        self.pending, self.written, self.taken, self.step, self.t = bytearray(), bytearray(), 0, step, 0.0
        self.good = self.bad = 0
        self.closed = False
        self.sim = Simulator(self.dut)
        self.sim.add_clock(1 / CLK)
        self.sim.add_process(self.mon.process)
        self.sim.add_testbench(self._imu, background=True)
        self.sim.add_testbench(self._pc, background=True)

    async def _imu(self, ctx):
        n = 0
        while not self.closed:
            sent = await drive_line(ctx, self.dut.imu_rx, line_transitions(
                encode_frame(n, [530, 495, 700, 520, 505, 512]), CPB, start=1))
            await ctx.tick().repeat(PERIOD - sent)
            n += 1

    async def _pc(self, ctx):
        while not self.closed:
            if self.pending:
                data = bytes(self.pending)
                self.pending.clear()
                await drive_line(ctx, self.dut.pc_rx, line_transitions(data, CPB, start=1))
            await ctx.tick().repeat(50)
            self.good = ctx.get(self.dut.calib_command.good)
            self.bad = ctx.get(self.dut.calib_command.bad)

    def _received(self):
        return bytes(b for b, _ in self.mon.decode(CPB))

    def write(self, data):
        self.pending += data
        self.written += data
        return len(data)

    def flush(self):
        pass

    def reset_input_buffer(self):
        self.taken = len(self._received())

    @property
    def in_waiting(self):
        self.t += self.step
        self.sim.run_until(self.t)
        return len(self._received()) - self.taken

    def read(self, n=1):
        data = self._received()[self.taken:self.taken + n]
        self.taken += len(data)
        return data

    def close(self):
        """Let the testbenches return (no coroutine left suspended for the collector)."""
        self.closed = True
        self.sim.run_until(self.t + 2 / RATE)


CAL = Calibration(sensitivity_g=1.5, acc_bias=(511.25, 513.5, 509.0),
                  gyro_bias=(530.2, 497.9, 512.0))


def test_register_values_are_the_offsets_in_q10_6():
    regs = dict(register_values(CAL))
    assert regs["acc_offset_ax"] == 511.25 * 64 and regs["acc_offset_ay"] == 513.5 * 64
    assert regs["gyro_offset_pitch"] == round(530.2 * 64) and regs["gyro_offset_roll"] == round(497.9 * 64)
    # nominal scales: 0, the datapath's defaults (which follow the range in force)
    assert regs["gyro_offset_yaw"] == 512 * 64       # for the gkf program
    assert all(regs[k] == 0 for k in regs if "scale" in k) and len(regs) == 12


def test_send_writes_every_register_with_an_acknowledgement():
    port = SimBoardPort()
    writes = register_values(CAL)
    assert send_calibration(port, writes, timeout=30) == len(writes)
    assert bytes(port.written) == b"".join(encode_calibration(REG[k], v) for k, v in writes)
    port.close()
    assert (port.good, port.bad) == (len(writes), 0)


def test_no_acknowledgement_is_an_error():
    import serial
    echo = serial.serial_for_url("loop://", timeout=0.01)     # echoes: never an attitude frame
    with pytest.raises(NoAcknowledgement, match="no acknowledgement of acc_offset_ax"):
        send_calibration(echo, register_values(CAL), timeout=0.2)


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "host", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("port, message", [("loop://", "no acknowledgement"),
                                           ("/dev/no-such-port", "cannot open serial port")])
def test_cli_send_failures_are_one_line(tmp_path, port, message):
    from tests.host.synth import make_log
    make_log(tmp_path / "still.bin", seconds=2, still=True, seed=1)
    r = run_cli("calibrate", tmp_path / "still.bin", "-o", tmp_path / "cal.json", "--flat",
                "--send", port, "--ack-timeout", "0.2")
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in r.stderr
    # the file is written before the send; a port that cannot be opened is found before
    # any work (docs/cli.md), so then nothing is written
    assert (tmp_path / "cal.json").is_file() == (port == "loop://")
