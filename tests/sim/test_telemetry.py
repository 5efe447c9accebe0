"""The relay's status frames in simulated board runs (Verilator, relay clock 16 x baud, 0.4 s):
every status frame equals the status port at its moment, counts exactly the IMU frames the PC
decoder got before it, and the accounting's frames still add up around them. The relay is a
--kalman --status one: attitude and status frames share the PC link with the IMU frames (one
Verilator build for this file and tests/host/test_status_log.py; the plain --status relay is
simulated in tests/gateware/test_status_tx.py)."""
from gateware.config import RelayConfig
from protocol.decode import decode_bytes
from sim.backends import Scenario, run_backend

RELAY = RelayConfig(clk_freq=16 * 115200, debounce_ms=2, status=True, status_period_s=0.05)
KALMAN_RELAY = RELAY.replace(kalman=True)
BASE = dict(motion="pitch-swing", seconds=0.4, rate=300, imu_boot_s=0.02, press_s=0.002,
            hold_s=0.006)
MIX = "flips:rate=1e-4;glitch:every=0.07,len=0.5;burst:at=0.2,len=0.003"


def test_status_and_attitude_frames_agree_with_port_model_decoder_and_accounting():
    s, _ = run_backend("verilator", Scenario(relay=KALMAN_RELAY, faults=MIX, **BASE))
    tm = s["telemetry"]
    assert tm["frames"] >= 7                    # every 50 ms over 0.4 s, none lost
    assert tm["port_differ"] == 0 and tm["port_agree"] == tm["frames"]
    assert tm["host_differ"] == 0 and tm["host_agree"] == tm["frames"]
    assert s["decoder"]["status_frames"] == tm["frames"]
    # each decoded (CRC good), none lost: consecutive sequence numbers
    assert [st.seq for st in decode_bytes(s["pc_bytes"]).status] == list(range(tm["frames"]))
    # the attitude frames are bit-exact with the model driven by the frames the framer
    # accepted (a damaged one it accepted included), and the merge counted every one
    assert s["fpga_vs_model_mismatches"] == 0 and s["attitude_frames"] >= 90
    assert s["frames_corrupted"] >= 1          # the case the framer-driven model is for
    st = s["relay_status"]
    assert st["att_sent"] == s["attitude_frames"]
    assert st["att_sent"] + st["att_dropped"] == st["framer_good"] == s["imu_frames_in"]
    # one frame accepted with a damaged counter: 32768 "missing" (docs/protocol.md), and the
    # PC decoder's the same plus the one frame lost while the framer was out of lock
    assert st["framer_missing"] == 32768 and s["decoder"]["missing"] == 32769
    # the faults were seen, on both sides
    last = tm["last"]
    assert last["imu_framing_errors"] + last["imu_breaks"] >= 1
    assert last["framer_bad"] + last["framer_resyncs"] >= 2
    # the status frames cost no IMU frame: the fates add up as without telemetry
    assert s["unaccounted"] == 0 and s["duplicated"] == 0 and s["phantom"] == 0
    assert (s["frames_delivered"] + s["frames_corrupted"] + sum(s["dropped"].values())
            == s["frames_sent"])
    assert s["dropped"]["fifo"] == 0 and s["relay_status"]["fifo_lost"] == 0


def test_clean_run_stream_is_the_imu_stream_plus_status_and_attitude_frames():
    s, _ = run_backend("verilator", Scenario(relay=KALMAN_RELAY, **BASE))
    assert s["stream_identical_without_attitude"] and s["fpga_vs_model_mismatches"] == 0
    assert s["stream_identical_without_status"] and s["frames_delivered"] == s["frames_sent"]
    assert s["telemetry"]["host_differ"] == s["telemetry"]["port_differ"] == 0
    assert s["decoder"]["skipped_bytes"] == 0 and s["decoder"]["bad_frames"] == 0

