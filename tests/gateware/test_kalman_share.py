"""bench.kalman_share's argument checks (its Yosys runs are a benchmark, not a test)."""
import pytest

from bench import kalman_share


def _fails(argv, capsys):
    with pytest.raises(SystemExit) as e:
        kalman_share.main(argv)
    assert e.value.code == 2
    return capsys.readouterr().err.strip().splitlines()[-1]


def test_an_unknown_program_is_one_line(capsys):
    assert "no datapath program 'foo'" in _fails(["--programs", "seed,foo"], capsys)


def test_an_earlier_run_is_not_replaced_without_force(tmp_path, capsys):
    (tmp_path / "plain.stat").write_text("kept")
    err = _fails(["--out", str(tmp_path)], capsys)
    assert "give --force" in err
    assert (tmp_path / "plain.stat").read_text() == "kept"


def test_out_must_be_a_directory(tmp_path, capsys):
    f = tmp_path / "f"
    f.write_text("x")
    assert "not a directory" in _fails(["--out", str(f)], capsys)
