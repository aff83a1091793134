"""The progress line (biped.experiments.progress): throttled, its ETA at this run's rate, on only
where asked, and read from the library's own progress lines."""

from __future__ import annotations

import io

import pytest

from biped.experiments.progress import Progress, clock, enabled


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def meter(**kw):
    c = Clock()
    stream = io.StringIO()
    return Progress(kw.pop("what", "track kneed"), stream=stream, on=True, now=c, **kw), c, stream


def test_eta_is_the_remaining_count_at_this_runs_rate_and_lines_are_throttled():
    p, c, stream = meter(total=20, unit="steps")
    c.t += 10
    p.update(2)  # two steps in 10 s: 18 more take 90 s
    assert p.printed[-1] == "[progress] track kneed: 2/20 steps (10 %), 0:10 elapsed, ETA 1:30"
    c.t += 0.5
    p.update(3)  # within a second of the last line: not printed
    assert len(p.printed) == 1
    c.t += 0.6
    p.update(4)
    assert len(p.printed) == 2 and p.printed[-1].endswith("ETA 0:44")  # 16 left at 4 per 11.1 s
    p.update(20)  # the last count is always printed
    assert p.printed[-1].startswith("[progress] track kneed: 20/20 steps (100 %)")
    assert stream.getvalue().splitlines() == p.printed


def test_a_resumed_run_counts_only_what_it_computes():
    p, c, _ = meter(what="study kneed", unit="points")
    p.read("kneed: 12 grid points, 8 already finished, 4 to compute")
    assert p.printed[-1] == "[progress] study kneed: 8/12 points (67 %), 0:00 elapsed"  # no rate yet: no ETA
    c.t += 60
    p.read("[9/12] k2000_c0.6: converged, COT 0.0500, wall 60.0 s, from seed, on w1")
    assert p.printed[-1].endswith("9/12 points (75 %), 1:00 elapsed, ETA 3:00")


def test_it_reads_the_optimizer_the_tracker_the_baseline_and_stability():
    p, c, _ = meter(what="optimize kneed", unit="iteration")
    p.read("kneed: stage 2/3 'min_cot' (420 variables, 380 constraints)")
    c.t += 5
    p.read("  iter   40  COT    0.14000  violation  1.00e-05  dual  1.00e-03     5.0 s")
    assert p.printed[-1] == "[progress] optimize kneed: stage 2/3 'min_cot', iteration 40, 0:05 elapsed"
    p.read("kneed: error 3.0e-06 > 1e-07: refining with 16 substeps")
    assert "refining with 16 substeps" in p.printed[-1]
    t, c, _ = meter(total=3, unit="steps")
    t.read("  partial first step done at t = 0.1000 s")  # not a step
    assert t.done is None
    c.t += 2
    t.read("  step 1 done at t = 0.3310 s")
    assert t.printed[-1] == "[progress] track kneed: 1/3 steps (33 %), 0:02 elapsed, ETA 0:04"
    b, c, _ = meter(what="baseline kneed", total=5, unit="runs")
    b.read("run 0: initial guess; 1 evaluations, 0.1 s; J 1.0000 -> 1.0000")
    c.t += 30
    b.read("  run 1  eval   200  best J    0.5000  error 1.000e-02  COT 0.2  speed 0.5  10.0 s")
    assert b.printed[-1] == "[progress] baseline kneed: run 1 eval 200, 0/5 runs (0 %), 0:30 elapsed"
    c.t += 1
    b.read("run 1: converged; 400 evaluations, 30.0 s; J 1.0000 -> 0.5000")
    assert b.printed[-1] == "[progress] baseline kneed: 1/5 runs (20 %), 0:31 elapsed, ETA 2:04"  # 4 x 31 s
    s, c, _ = meter(what="stability kneed")
    s.read("  closed loop: plant + controller: its fixed point ...")
    assert s.printed[-1] == "[progress] stability kneed: closed loop, 0:00 elapsed"


def test_watch_passes_every_line_on_and_does_nothing_when_off():
    seen = []
    p, _, stream = meter(total=2, unit="steps")
    say = p.watch(seen.append)
    say("  step 1 done at t = 0.3 s")
    say("something else")
    assert seen == ["  step 1 done at t = 0.3 s", "something else"] and len(p.printed) == 1
    off = Progress("x", on=False)
    assert off.watch(seen.append) == seen.append  # no meter in the way of the log
    off.update(1, 2)
    assert off.printed == []


def test_enabled_by_flag_then_environment_then_terminal(monkeypatch):
    class Tty(io.StringIO):
        def isatty(self):
            return True

    monkeypatch.delenv("BIPED_PROGRESS", raising=False)
    assert not enabled(stream=io.StringIO()) and enabled(stream=Tty())
    monkeypatch.setenv("BIPED_PROGRESS", "1")
    assert enabled(stream=io.StringIO())
    monkeypatch.setenv("BIPED_PROGRESS", "0")
    assert not enabled(stream=Tty()) and enabled(True, stream=io.StringIO())
    assert not enabled(False, stream=Tty())


@pytest.mark.parametrize("s, text", [(0, "0:00"), (59.6, "1:00"), (3725, "1:02:05")])
def test_clock(s, text):
    assert clock(s) == text


def test_report_counts_its_mechanisms_on_the_progress_line(tmp_path, capfd):
    """biped report --progress: a [k/N] line as it moves to each mechanism, and the progress line."""
    from biped.cli.main import main

    empty = tmp_path / "no_gaits"
    empty.mkdir()
    assert main(["report", "-m", "kneed", "semi_compass", "--gaits", str(empty), "--allow-missing-gaits",
                 "--no-snapshots", "--out", str(tmp_path / "rep"), "--progress"]) == 0
    out, err = capfd.readouterr()
    assert "[0/2] mechanisms done; now kneed" in out and "[1/2] mechanisms done; now semi_compass" in out
    assert "[2/2] mechanisms done" in out
    assert "[progress] report: 2/2 mechanisms (100 %)" in err
