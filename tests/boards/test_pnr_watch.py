"""The board build's watch on nextpnr's router (boards.pnr_watch) and its seed retry."""
import stat
import sys
import textwrap

from boards.build import build_board
from boards.pnr_watch import router_stalled

HEAD = ("Info: Routing 11461 arcs.\n"
        "Info:            |   (re-)routed arcs  |   delta    | remaining|       time spent     |\n"
        "Info:    IterCnt |  w/ripup   wo/ripup |  w/r  wo/r |      arcs| batch(sec) total(sec)|\n")


def _line(it, remaining):
    return (f"Info: {it:10d} | {it // 2:8d} {it // 2:10d} | 1000    0 | {remaining:9d}|"
            "       0.18      25.24|\n")


def _log(points):
    return HEAD + "".join(_line(it, r) for it, r in points)


def test_a_route_that_keeps_making_progress_is_not_stalled():
    # slow but progressing: a new low every 100 000 iterations
    pts = [(k * 1000, 5000 - k // 100) for k in range(1, 600)]
    assert not router_stalled(_log(pts), 150_000)
    assert not router_stalled(_log([(1000, 9190), (26354, 0)]), 1)     # routed


def test_a_constant_remaining_count_is_a_stall_after_the_limit():
    pts = [(k * 1000, 3000 - k) for k in range(1, 21)] + [(k * 1000, 1241) for k in range(21, 600)]
    text = _log(pts)
    assert router_stalled(text, 150_000)
    # the limit counts from the last new low (1241 at 21 000): not yet at 170 000
    assert not router_stalled(_log(pts[:170]), 150_000)
    assert router_stalled(_log(pts[:171]), 150_000)


def test_a_second_routing_pass_starts_its_own_count():
    stalled = [(k * 1000, 1241) for k in range(1, 200)]
    fresh = [(k * 1000, 900 - k) for k in range(1, 50)]
    assert not router_stalled(_log(stalled) + _log(fresh), 150_000)


FAKE_NEXTPNR = """\
import os, sys, time
args = sys.argv[1:]
opt = lambda k: args[args.index(k) + 1]
open(os.environ["FAKE_PIDS"], "a").write(f"{os.getpid()} {' '.join(args)}\\n")
with open(opt("--log"), "w") as log:
    log.write(HEAD)
    if "--seed" not in args:            # the default seed: a router that never converges
        for k in range(1, 400):
            log.write(LINE.format(it=k * 1000, r=1241))
        log.flush()
        time.sleep(120)
        sys.exit(3)
    log.write(LINE.format(it=26354, r=0))
    log.write("Info: Device utilisation:\\nInfo: \\t ICESTORM_LC:  3208/ 5280    60%\\n\\n")
    log.write("Info: Max frequency for clock 'clk': 35.97 MHz (FAIL at 40.00 MHz)\\n")
open(opt("--asc"), "w").write(".comment fake\\n")
"""


def _tool(path, body, prelude=""):
    path.write_text(f"#!{sys.executable}\n" + prelude + textwrap.dedent(body))
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return str(path)


def test_a_stalled_route_is_stopped_and_placed_again_with_another_seed(tmp_path, monkeypatch, capsys):
    """The real build script runs with stand-ins for the tools: the default seed's nextpnr
    stalls (and would sleep for 2 minutes), the build stops it and routes with --seed 2."""
    tools = tmp_path / "tools"
    tools.mkdir()
    line = "Info: {it:10d} |     9903      14600 |  351   643 | {r:9d}|       0.43      10.41|\n"
    pids = tmp_path / "pids"
    monkeypatch.setenv("FAKE_PIDS", str(pids))
    monkeypatch.setenv("YOSYS", _tool(tools / "yosys", """\
        import sys
        open("imu_relay_board.json", "w").write("{}")
        """))
    monkeypatch.setenv("NEXTPNR_ICE40", _tool(tools / "nextpnr", FAKE_NEXTPNR,
                                              prelude=f"HEAD = {HEAD!r}\nLINE = {line!r}\n"))
    monkeypatch.setenv("ICEPACK", _tool(tools / "icepack", """\
        import sys
        open(sys.argv[2], "wb").write(open(sys.argv[1], "rb").read())
        """))
    out = tmp_path / "build"
    summary = build_board("icebreaker", out_dir=out)
    assert summary["route_seed"] == 2
    assert summary["fmax"]["clk"]["fmax_mhz"] == 35.97
    runs = pids.read_text().splitlines()
    assert len(runs) == 2 and "--seed" not in runs[0] and "--seed 2" in runs[1]
    stalled_pid = int(runs[0].split()[0])
    try:        # gone, or a zombie that nobody has reaped yet (its parent, sh, was stopped too)
        alive = open(f"/proc/{stalled_pid}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        alive = False
    assert not alive, "the stalled nextpnr was left running"
    assert "placing again with --seed 2" in capsys.readouterr().err
