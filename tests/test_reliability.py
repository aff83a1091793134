"""Nothing lost, nothing silently wrong (issue 26): every bad flag, file and output path refused
before the work with one line and exit 2; atomic writes (a writer killed mid-write leaves the old
file whole); interrupts end with one line and exit 130, no traceback, no orphan process or
shared-memory segment; checkpoints keyed by the problem; strict JSON in every record.

Fast: in-process ``main`` for the refusals (they happen before any work), subprocesses with a
timeout for kills and interrupts, tiny problems (``--segments 2 --stages feasible``, ``--steps 1``).
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from biped.cli.main import main
from biped.robots.params import DEFAULT_PARAMS

TINY = ["--segments", "2", "--stages", "feasible"]


def _one_line_error(capsys, *fragments: str) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    return lines[0]


def _params(tmp_path: Path, section_line: str, replacement: str) -> Path:
    text = DEFAULT_PARAMS.read_text()
    assert section_line in text
    p = tmp_path / "robot.toml"
    p.write_text(text.replace(section_line, replacement, 1))
    return p


# ---- flags: every numeric flag checked before the work -----------------------------------------

BAD_FLAGS = [
    (["optimize", "-m", "semi_compass", "--speed", "-1"], "speed"),
    (["optimize", "-m", "semi_compass", "--speed", "0"], "speed"),
    (["optimize", "-m", "semi_compass", "--speed", "nan"], "speed"),
    (["optimize", "-m", "semi_compass", "--speed", "inf"], "speed"),
    (["optimize", "-m", "semi_compass", "--segments", "0"], "segments"),
    (["optimize", "-m", "semi_compass", "--segments", "-2"], "segments"),
    (["optimize", "-m", "semi_compass", "--friction-margin", "2"], "friction_margin"),
    (["optimize", "-m", "semi_compass", "--clearance", "nan"], "clearance"),
    (["optimize", "-m", "semi_compass", "--error-tol", "nan"], "--error-tol"),
    (["optimize", "-m", "semi_compass", "--error-tol", "0"], "--error-tol"),
    (["optimize", "-m", "semi_compass", "--substeps", "0"], "substeps"),
    (["optimize", "-m", "semi_compass", "--accept", "feasible=nan:1e-5"], "acceptance point"),
    (["optimize", "-m", "semi_compass", "--mass-scales", "nan"], "mass"),
    (["optimize", "-m", "springy_shin", "--optimize-stiffness", "500:inf"], "--optimize-stiffness"),
    (["optimize", "-m", "semi_compass", "--impulse-floor", "-1"], "impulse_floor"),
    (["optimize", "-m", "semi_compass", "--knee-margin", "nan"], "knee_margin"),
    (["study", "-m", "semi_compass", "--speed", "nan"], "--speed"),
    (["study", "-m", "semi_compass", "--segments", "0"], "--segments"),
    (["study", "-m", "semi_compass", "--workers", "0"], "--workers"),
    (["optimize", "-m", "semi_compass", "--tracking-gain", "kp=nan"], "kp"),
    (["track", "--steps", "1", "--noise", "nan"], "noise"),
    (["track", "--steps", "1", "--noise-rate", "-1"], "noise_rate"),
    (["track", "--steps", "1", "--gain", "impulse_horizon=nan"], "impulse_horizon"),
    (["track", "--steps", "1", "--gain", "kp=inf"], "kp"),
    (["track", "--steps", "1", "--gain", "friction_margin=1.5"], "friction_margin"),
    (["track", "--steps", "1", "--gain", "max_iter=0"], "max_iter"),
    (["track", "--steps", "1", "--gain", "f_min=-1"], "f_min"),
    (["track", "--steps", "1", "--gain", "phase_variable=bogus"], "phase_variable"),
    (["track", "--steps", "1", "--push-time", "0.1", "--push-impulse", "nan"], "push_impulse"),
    (["track", "--steps", "1", "--push-time", "100", "--push-impulse", "1"], "push_time"),
    (["track", "--steps", "1", "--ground-step-height", "0.01"], "ground_step_height"),
    (["track", "--steps", "0"], "steps"),
    (["track", "--steps", "1", "--mass-scale", "nan"], "mass_scale"),
    (["track", "--steps", "1", "--plant-dt", "0"], "dt"),
    (["simulate", "--sample-dt", "0"], "sample_dt"),
    (["simulate", "--sample-dt", "-1"], "sample_dt"),
    (["simulate", "--sample-dt", "nan"], "sample_dt"),
    (["simulate", "--steps", "0"], "steps"),
]


@pytest.mark.parametrize("argv,field", BAD_FLAGS, ids=[" ".join(a) for a, _ in BAD_FLAGS])
def test_a_bad_flag_is_one_line_naming_it_exit_2(argv, field, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    if argv[0] in ("optimize", "study") and "--segments" not in argv:
        argv = argv + ["--segments", "2"]  # were a check missing, the solve would be short
    if argv[0] == "optimize" and "--stages" not in argv and "--accept" not in argv:
        argv = argv + ["--stages", "feasible"]
    if argv[0] == "optimize" and "--accept" in argv:
        argv = argv + ["--stages", "feasible"]
    out = tmp_path / ("st" if argv[0] == "study" else "out.json")
    t0 = time.perf_counter()
    assert main(argv + ["--out", str(out)]) == 2
    _one_line_error(capsys, field)
    assert time.perf_counter() - t0 < 30  # before any solve or walk
    assert not (tmp_path / "out.json").exists()


def test_simulate_steps_0_leaves_an_existing_record_as_it_was(tmp_path, capsys):
    old = tmp_path / "rec.json"
    old.write_text('{"old": true}')
    assert main(["simulate", "--steps", "0", "--out", str(old)]) == 2
    assert old.read_text() == '{"old": true}'


# ---- files: every field of a parameter or gait file ----------------------------------------------

BAD_PARAMS = [
    ("mass = 0.55 ", "mass = 1e10 ", "thigh.mass"),
    ("mass = 0.55 ", "mass = 1e300 ", "thigh.mass"),
    ("mass = 0.45 ", "mass = 5e3 ", "shin.mass"),
    ("length = 0.22           # m, hip", "length = 20.0           # m, hip", "thigh.length"),
    ("stiffness = 2000.0 ", "stiffness = 1e9 ", "springy_shin.stiffness"),
    ("friction = 0.8 ", "friction = 0 ", "environment.friction"),
    ("inertia = 2.5e-3 ", "inertia = 1e6 ", "thigh.inertia"),
]


@pytest.mark.parametrize("old,new,field", BAD_PARAMS, ids=[f for *_, f in BAD_PARAMS] * 1)
@pytest.mark.parametrize("command", [["track", "--steps", "1"], ["optimize", "-m", "semi_compass", *TINY],
                                     ["simulate", "--demo"], ["info"]])
def test_an_unphysical_robot_is_refused_naming_the_field(command, old, new, field, tmp_path, capsys):
    p = _params(tmp_path, old, new)
    out = [] if command == ["info"] else ["--out", str(tmp_path / "out.json")]
    assert main(command + ["--params", str(p)] + out) == 2
    _one_line_error(capsys, field)


@pytest.mark.parametrize("period", [-1.0, 0.0, None, "nan"])
def test_a_gait_file_with_a_bad_period_is_refused(period, tmp_path, capsys):
    from biped.robots.paths import committed_gait

    doc = json.loads(committed_gait("kneed").read_text())
    doc["period"] = float("nan") if period == "nan" else period
    bad = tmp_path / "gait.json"
    bad.write_text(json.dumps(doc))
    assert main(["track", "--steps", "1", "--gait", str(bad), "--out", str(tmp_path / "t.json")]) == 2
    assert "period" in capsys.readouterr().err


def test_the_gains_are_checked_when_made():
    from biped.control.track.gains import RANGES, WBCGains

    WBCGains()
    for name in RANGES:
        if name in ("max_iter", "mass_sample_every"):
            bad = [0, -1]
        else:
            bad = [float("nan"), -1.0, 1e12]
        for value in bad:
            with pytest.raises(ValueError, match=name):
                WBCGains(**{name: value})


# ---- paths: every output checked before the work -----------------------------------------------

def _outputs(tmp_path: Path) -> dict[str, list[str]]:
    """command -> its argv without the output (appended by the test)."""
    gait = str(Path(__file__).resolve().parents[1] / "gaits" / "kneed.json")
    return {
        "simulate": ["simulate", "--out"],
        "track": ["track", "--steps", "1", "--out"],
        "optimize": ["optimize", "-m", "semi_compass", *TINY, "--checkpoint-dir", str(tmp_path / "ck"), "--out"],
        "show": ["show", "--run", gait, "--html"],
        "urdf": ["urdf", "--out"],
        "figures": ["figures", "--run", gait, "--out"],
        "report": ["report", "--no-snapshots", "--out"],
        "baseline": ["baseline", "--checkpoint-dir", str(tmp_path / "ck"), "--out"],
        "study": ["study", "-m", "semi_compass", "--out"],
    }


FOLDER_OUTPUT = {"urdf", "figures", "report", "baseline", "study"}
COMMANDS = ["simulate", "track", "optimize", "show", "urdf", "figures", "report", "baseline", "study"]


@pytest.mark.parametrize("case", ["a file in the path", "the wrong kind", "a fifo"])
@pytest.mark.parametrize("command", COMMANDS)
def test_an_unwritable_output_is_refused_before_the_work(command, case, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    if case == "a file in the path":
        target = blocker / "out"
    elif case == "the wrong kind":  # a folder where a file is expected, a file where a folder is
        target = blocker if command in FOLDER_OUTPUT else tmp_path
    else:
        target = tmp_path / "fifo"
        os.mkfifo(target)
    t0 = time.perf_counter()
    assert main(_outputs(tmp_path)[command] + [str(target)]) == 2
    _one_line_error(capsys, str(target))
    assert time.perf_counter() - t0 < 30
    assert blocker.read_text() == "x"
    if case == "a fifo":
        assert not target.is_file()  # never renamed over


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder")
@pytest.mark.parametrize("command", ["simulate", "track", "optimize", "urdf"])
def test_a_read_only_folder_is_refused(command, tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        target = ro if command in FOLDER_OUTPUT else ro / "out.json"
        assert main(_outputs(tmp_path)[command] + [str(target)]) == 2
        _one_line_error(capsys, "not writable")
    finally:
        ro.chmod(0o755)


def test_optimize_never_overwrites_without_force(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "mine.json"
    out.write_text("keep")
    assert main(["optimize", "-m", "semi_compass", *TINY, "--out", str(out)]) == 2
    _one_line_error(capsys, "--force")
    assert out.read_text() == "keep"


def test_optimize_writes_outside_the_committed_gaits_by_default():
    from biped.cli.main import build_parser

    args = build_parser().parse_args(["optimize", "-m", "kneed"])
    assert args.out is None and not args.force
    src = (Path(__file__).resolve().parents[1] / "biped" / "cli" / "optimize.py").read_text()
    assert 'f"runs/{args.mechanism}_gait.json"' in src


def test_make_gaits_names_every_output_and_forces_it():
    text = (Path(__file__).resolve().parents[1] / "scripts" / "make_gaits.sh").read_text()
    cmds, cur = [], ""
    for line in text.splitlines():
        if line.lstrip().startswith("#") and not cur:
            continue
        cur += line.rstrip().removesuffix("\\") + " "
        if not line.rstrip().endswith("\\"):
            if cur.startswith("biped optimize"):
                cmds.append(cur.split())
            cur = ""
    assert cmds
    for words in cmds:
        assert "--force" in words and words[words.index("--out") + 1].startswith("gaits/"), words


def test_a_full_disk_is_one_line_and_the_old_file_stays(tmp_path, capsys, monkeypatch):
    """ENOSPC in the middle of the write: exit 2, one line, the old record whole, no temporary left."""
    import biped.robots.atomic as atomic

    out = tmp_path / "rec.json"
    out.write_text('{"old": true}')

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic.os, "fsync", full)
    assert main(["simulate", "--out", str(out)]) == 2
    _one_line_error(capsys, "no space left", str(out))
    assert out.read_text() == '{"old": true}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.json"]


# ---- atomicity: a writer killed mid-write ----------------------------------------------------------

_WRITER = r"""
import os, sys, time
import biped.robots.atomic as atomic
from biped.control.formats.jsonio import write_bytes_atomic
mode, path = sys.argv[1], sys.argv[2]
if mode == "stall":  # the data written, killed before the rename
    def slow(fd):
        print("writing", flush=True)
        time.sleep(60)
    atomic.os.fsync = slow
else:
    print("writing", flush=True)
write_bytes_atomic(path, b"n" * (200 * 2**20))
"""


@pytest.mark.parametrize("mode,delay", [("stall", 0.0), ("race", 0.05), ("race", 0.2)])
def test_a_writer_killed_mid_write_leaves_the_old_file_whole(mode, delay, tmp_path):
    target = tmp_path / "big.bin"
    old = b"old contents\n" * 1000
    target.write_bytes(old)
    p = subprocess.Popen([sys.executable, "-c", _WRITER, mode, str(target)], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "writing"
        time.sleep(delay)
        p.send_signal(signal.SIGKILL)
        p.wait(30)
    finally:
        if p.poll() is None:
            p.kill()
    data = target.read_bytes()
    assert data == old or data == b"n" * (200 * 2**20)  # whole: the old one, or (a fast disk) the new one
    if mode == "stall":
        assert data == old


def test_checkpoints_and_figures_are_written_by_the_atomic_writer():
    """No writer of its own: checkpoints, the study store, the URDFs, the report, the figures."""
    root = Path(__file__).resolve().parents[1]
    for rel in ("control/optimize/solve.py", "experiments/study.py", "robots/generate.py", "viz/report.py",
                "viz/figures.py", "viz/progress_figure.py", "viz/study_figures.py", "viz/meshcat_view.py"):
        src = (root / rel).read_text()
        assert ".write_text(" not in src and "savefig(path" not in src and "tmp.replace(" not in src, rel
        # the atomic writer itself, or the figures' _save (which goes through save_figure)
        assert "_atomic" in src or "save_figure" in src or "from biped.viz.figures import _save" in src, rel


# ---- strict JSON -----------------------------------------------------------------------------------

def _strict(text: str):
    def bad(token):
        raise AssertionError(f"non-strict JSON token {token}")
    return json.loads(text, parse_constant=bad)


def test_strict_json_writer():
    import tempfile

    from biped.control.formats.jsonio import write_json
    with tempfile.TemporaryDirectory() as d:
        p = write_json(Path(d) / "x.json", {"a": float("nan"), "b": [float("inf"), 1.0]})
        assert _strict(p.read_text()) == {"a": None, "b": [None, 1.0]}


@pytest.mark.parametrize("flags", [["--noise", "10"], ["--noise-rate", "1e6"]])
def test_a_walk_without_a_successful_qp_solve_prints_n_a_and_writes_strict_json(flags, tmp_path, capsys):
    out = tmp_path / "t.json"
    assert main(["track", "--steps", "1", "--out", str(out)] + flags) == 1
    text = capsys.readouterr()
    assert "Traceback" not in text.err and "n/a" in text.out and f"wrote {out}" in text.out
    _strict(out.read_text())


# ---- checkpoint keys -------------------------------------------------------------------------------

def test_a_checkpoint_of_another_robot_is_not_resumed(tmp_path):
    import numpy as np

    from biped.control.optimize.nlp import GaitNLP, TranscriptionOptions
    from biped.control.optimize.solve import load_checkpoint, problem_key, save_checkpoint
    from biped.dynamics.model import load_model
    from biped.robots.params import load_params

    opts = TranscriptionOptions(segments=2)
    a = GaitNLP(load_model("semi_compass"), opts)
    other = load_params(_params(tmp_path, "friction = 0.8 ", "friction = 0.3 "))
    b = GaitNLP(load_model("semi_compass", other), opts)
    assert (a.n, a.m) == (b.n, b.m) and problem_key(a) != problem_key(b)
    ck = tmp_path / "ck.npz"
    save_checkpoint(ck, np.zeros(a.n), a)
    assert load_checkpoint(ck, a) is not None
    assert load_checkpoint(ck, b) is None


# ---- interrupts ------------------------------------------------------------------------------------

def _marked_processes(marker: str) -> list[int]:
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if marker.encode() in (d / "environ").read_bytes():
                    pids.append(int(d.name))
            except OSError:
                pass
    return pids


def _interrupt(argv: list[str], cwd: Path, wait_for: str, sig: int, delay: float = 0.3, timeout: float = 120):
    marker = f"BIPED_TEST_MARK={uuid.uuid4().hex}"
    env = {**os.environ, "PYTHONUNBUFFERED": "1", marker.split("=")[0]: marker.split("=")[1]}
    shm_before = set(os.listdir("/dev/shm")) if os.path.isdir("/dev/shm") else set()
    # a terminal's Ctrl-C: SIGINT at its default in the child, even where this test runs with it
    # ignored (a background job, as CI may run us), so that Python installs its KeyboardInterrupt
    p = subprocess.Popen([sys.executable, "-m", "biped.cli.main", *argv], cwd=cwd, env=env, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        seen = []
        deadline = time.monotonic() + timeout
        for line in p.stdout:
            seen.append(line)
            if wait_for in line:
                break
            assert time.monotonic() < deadline, "".join(seen)
        time.sleep(delay)
        p.send_signal(sig)
        out, err = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    time.sleep(0.5)
    left = _marked_processes(marker.split("=")[1])
    shm_after = set(os.listdir("/dev/shm")) if os.path.isdir("/dev/shm") else set()
    return p.returncode, err, left, shm_after - shm_before


INTERRUPTS = [
    (["optimize", "-m", "semi_compass", *TINY, "--checkpoint-dir", "ck"], "iter    2", signal.SIGINT, "ck"),
    (["optimize", "-m", "semi_compass", *TINY, "--checkpoint-dir", "ck"], "iter    2", signal.SIGTERM, "ck"),
    (["track", "--steps", "3"], "tracking", signal.SIGINT, "nothing written"),
    (["track", "--steps", "3"], "tracking", signal.SIGTERM, "nothing written"),
    (["track", "--steps", "3", "--controller-process"], "tracking", signal.SIGINT, "nothing written"),
    (["simulate", "--steps", "3"], "simulating", signal.SIGINT, "nothing written"),
]


@pytest.mark.parametrize("argv,wait_for,sig,says", INTERRUPTS,
                         ids=[f"{' '.join(a[:1] + a[-1:])}-{s.name}" for a, _, s, _ in INTERRUPTS])
def test_an_interrupt_is_one_line_exit_130(argv, wait_for, sig, says, tmp_path):
    rc, err, left, shm = _interrupt(argv, tmp_path, wait_for, sig)
    assert rc == 130, err
    assert "Traceback" not in err and "Warning" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("biped: interrupted"), err
    assert says in lines[0]
    assert not left, f"processes left: {left}"
    assert not shm, f"shared memory left: {shm}"


def test_optimize_resumes_after_an_interrupt(tmp_path):
    """Interrupted after its first checkpoint, the same command resumes from it."""
    argv = ["optimize", "-m", "semi_compass", *TINY, "--checkpoint-dir", "ck"]
    rc, err, _, _ = _interrupt(argv, tmp_path, "iter   11", signal.SIGINT, delay=0.0)
    assert rc == 130, err
    assert list((tmp_path / "ck").glob("*.npz"))
    p = subprocess.run([sys.executable, "-m", "biped.cli.main", *argv], cwd=tmp_path, text=True,
                       capture_output=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "resuming from checkpoint" in p.stdout and "wrote runs/semi_compass_gait.json" in p.stdout


@pytest.mark.slow
def test_a_study_interrupt_shuts_dask_down_quietly(tmp_path):
    argv = ["study", "-m", "semi_compass", "--segments", "2", "--stages", "feasible", "--speed", "0.5:0.7:3",
            "--workers", "1", "--out", "st", "--no-plots"]
    rc, err, left, _ = _interrupt(argv, tmp_path, "grid points", signal.SIGINT, delay=3.0)
    assert rc == 130, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "interrupted" in lines[0] and "resume" in lines[0], err
    assert not left


# ---- bounded work ----------------------------------------------------------------------------------

def test_a_qp_over_its_time_cap_fails_the_tick_and_three_end_the_walk(tmp_path, capsys, monkeypatch):
    """Every solve 'too slow' (a cap of 0 s): the tick falls back, is not retried, and three in a
    row end the walk, flagged; the summary prints n/a for the QP time, exit 1."""
    import biped.control.track.wbc as wbc

    monkeypatch.setattr(wbc, "SOLVE_TIME_CAP", 0.0)
    out = tmp_path / "t.json"
    assert main(["track", "--steps", "1", "--out", str(out)]) == 1
    text = capsys.readouterr().out
    assert "controller:too_slow" in text and "QP solve p50 n/a" in text and "FLAG no QP solve succeeded" in text
    rec = _strict(out.read_text())
    assert rec["summary"]["ticks"] == 3


def test_a_solve_slow_only_on_the_wall_clock_is_not_failed(tmp_path, capsys, monkeypatch):
    """A machine that deschedules the simulation makes solves slow on the wall clock but not in
    the thread's CPU time: the walk is not failed for it (the same walk with the CPU time slow is)."""
    import biped.control.track.wbc as wbc

    class Clock:  # time.perf_counter jumps a second between any two calls
        def __init__(self):
            self.t = 0.0

        def __call__(self):
            self.t += 1.0
            return self.t

    class FakeTime:
        def __init__(self, perf, cpu):
            self.perf_counter, self.thread_time = perf, cpu

    import time as real

    monkeypatch.setattr(wbc, "time", FakeTime(Clock(), real.thread_time))
    out = tmp_path / "t.json"
    assert main(["track", "--steps", "1", "--out", str(out)]) == 0
    assert "controller:too_slow" not in capsys.readouterr().out
    monkeypatch.setattr(wbc, "time", FakeTime(Clock(), Clock()))
    assert main(["track", "--steps", "1", "--out", str(tmp_path / "t2.json")]) == 1
    assert "controller:too_slow" in capsys.readouterr().out


_HEAVY = r"""
import sys
import biped.robots.params as P
P._RANGES["thigh"]["mass"] = (1e-6, 1e300, "kg")  # past the parameter check: the controller's own bound
from biped.cli.main import main
sys.exit(main(["track", "--steps", "1", "--params", sys.argv[1], "--out", sys.argv[2]]))
"""


def test_a_robot_that_stalls_the_qp_ends_flagged_not_hanging(tmp_path):
    """A 1e10 kg thigh (refused by the parameter check, let through here) made each ProxQP solve
    take seconds and the walk minutes per tick: now three solves over the cap end it."""
    p = _params(tmp_path, "mass = 0.55 ", "mass = 1e10 ")
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-c", _HEAVY, str(p), str(tmp_path / "t.json")], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 1, r.stderr
    assert "controller:too_slow" in r.stdout and "Traceback" not in r.stderr
    assert time.monotonic() - t0 < 300


def test_optimize_keeps_its_solve_when_the_gait_cannot_be_written(tmp_path, capsys, monkeypatch):
    """The disk fills during the solve: exit 2, the gait not written, the finished solve in the
    checkpoints, and the same command again writes it without solving."""
    import biped.control.formats.gait as gait_format
    from biped.control.formats.jsonio import OutputError

    monkeypatch.chdir(tmp_path)
    argv = ["optimize", "-m", "semi_compass", *TINY, "--checkpoint-dir", "ck", "--out", "g.json"]
    real = gait_format.write_gait

    def full(*a, **k):
        raise OutputError("cannot write g.json: no space left on the device")

    monkeypatch.setattr(gait_format, "write_gait", full)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "no space left" in err and "run the same command again" in err and "Traceback" not in err
    monkeypatch.setattr(gait_format, "write_gait", real)
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "finished before" in out and "wrote g.json" in out
