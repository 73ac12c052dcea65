"""Every broken file under tests/data/broken gets its one-line error from `swarmpilot config check`."""

import pathlib
import subprocess
import sys

import pytest

from swarmpilot.gcs.cli import main

ROOT = pathlib.Path(__file__).resolve().parents[3]
BROKEN = sorted((ROOT / "tests" / "data" / "broken").glob("*.yaml"))


def _expected(path: pathlib.Path) -> str:
    first = path.read_text().splitlines()[0]
    if not first.startswith("# expect: "):
        raise ValueError(f"{path.name} lacks an '# expect: ' first line")
    return first.removeprefix("# expect: ")


def test_there_is_a_broken_file_for_every_error_class():
    assert len(BROKEN) >= 25


@pytest.mark.parametrize("path", BROKEN, ids=lambda p: p.stem)
def test_broken_file_is_rejected_with_one_line_naming_file_field_and_problem(path, capsys, monkeypatch):
    monkeypatch.chdir(path.parent)
    rc = main(["config", "check", path.name])
    out, err = capsys.readouterr()
    assert rc == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 2, err  # the error line and the count of invalid files
    assert lines[0].startswith("error: ")
    assert _expected(path) in lines[0]
    assert "Traceback" not in err


def test_config_check_reports_every_bad_file_and_still_accepts_good_ones(capsys):
    good = str(ROOT / "config" / "missions" / "corridor.yaml")
    rc = main(["config", "check", str(BROKEN[0]), good, str(BROKEN[1])])
    out, err = capsys.readouterr()
    assert rc == 2
    assert err.count("error: ") == 2
    assert "2 of 3 file(s) invalid" in err
    assert "ok, mission 'corridor'" in out


def test_the_installed_command_prints_no_traceback_for_a_missing_file(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "swarmpilot.gcs.cli", "config", "check", str(tmp_path / "none.yaml")],
        capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.splitlines()[0].endswith("none.yaml: file not found")
    assert "Traceback" not in proc.stderr
