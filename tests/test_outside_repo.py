"""The command run from a folder outside the repository does what it does inside it: the
committed gaits and URDFs come from the installed package, not the working directory; a named
input that is missing is a one-line error with exit 2, never a silent fallback."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from biped.cli.main import main
from biped.robots.paths import committed_gait, gaits_dir


def biped_cli(cwd: Path, *argv: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": ""}  # the installed package only, not the repository on sys.path
    return subprocess.run([sys.executable, "-m", "biped.cli.main", *argv], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def test_the_committed_gaits_are_package_data():
    assert gaits_dir().name == "gaits" and committed_gait("kneed").is_file()
    for name in ("robust/kneed_steep.json", "seeds/kneed.json"):
        assert (gaits_dir() / name).is_file()


def test_simulate_outside_the_repository_replays_the_committed_gait(tmp_path):
    r = biped_cli(tmp_path, "simulate", "-m", "semi_compass", "--out", "s.json")
    assert r.returncode == 0, r.stderr
    assert "the first sample of gaits/semi_compass.json (the committed gait)" in r.stdout
    rec = json.loads((tmp_path / "s.json").read_text())  # a relative --out is the working directory's
    assert rec["schema"] == "biped-sim/1" and rec["steps_completed"] == 1 and not rec["fell"]


def test_simulate_of_another_robot_needs_its_gait_or_the_demo(tmp_path, monkeypatch, capsys):
    from biped.robots.params import DEFAULT_PARAMS

    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "-m", "kneed", "--params", str(DEFAULT_PARAMS), "--out", "x.json"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "committed gaits are for the default robot" in err
    assert "--gait FILE" in err and "--demo" in err and not (tmp_path / "x.json").exists()


def test_track_outside_the_repository_walks_the_committed_gait(tmp_path):
    r = biped_cli(tmp_path, "track", "-m", "semi_compass", "--steps", "2", "--out", "t.json")
    assert r.returncode == 0, r.stderr
    rec = json.loads((tmp_path / "t.json").read_text())
    assert rec["schema"] == "biped-track/1" and rec["summary"]["steps_completed"] == 2


def test_report_without_gaits_is_an_error_unless_allowed(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "empty").mkdir()
    assert main(["report", "--out", "rep", "--gaits", "empty", "--no-snapshots"]) == 2
    err = capsys.readouterr().err
    assert "no gait file of" in err and "--allow-missing-gaits" in err and not (tmp_path / "rep").exists()
    assert main(["report", "--out", "rep", "--gaits", "empty", "--baseline-dir", "empty", "--bench", "empty",
                 "--mechanisms", "semi_compass", "--allow-missing-gaits"]) == 0
    assert (tmp_path / "rep" / "index.html").is_file()
    assert main(["report", "--out", "rep", "--baseline-dir", "nope"]) == 2
    assert "--baseline-dir nope: no such folder" in capsys.readouterr().err


@pytest.mark.slow
def test_report_outside_the_repository_shows_the_committed_gait(tmp_path):
    r = biped_cli(tmp_path, "report", "--out", "rep", "--mechanisms", "semi_compass", "--no-snapshots")
    assert r.returncode == 0, r.stderr
    index = (tmp_path / "rep" / "index.html").read_text()
    assert "semi_compass/semi_compass_stick_diagram.png" in index and "semi_compass/semi_compass_gait.html" in index


def test_help_lists_the_commands_and_the_exit_codes(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for cmd in ("info", "urdf", "simulate", "optimize", "track", "baseline", "study", "show", "figures", "report"):
        assert f"\n    {cmd} " in out, cmd
    for code in ("0 ", "1 ", "2 ", "3 ", "130 "):
        assert f"\n  {code}" in out
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.strip() == f"biped {__import__('biped').__version__}"


def test_an_interrupt_is_one_line_and_exit_130(monkeypatch, capsys):
    import biped.cli.info

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(biped.cli.info, "run", interrupted)
    assert main(["info"]) == 130
    assert capsys.readouterr().err == "biped: interrupted\n"
