"""bench/largest_survived.py: the bracketing search on walks with a known outcome."""

import pytest
from bench_module import bench_module


@pytest.fixture(scope="module")
def bench():
    with bench_module("largest_survived", "largest_survived") as mod:
        yield mod


def test_the_search_brackets_a_threshold_to_the_requested_width(bench):
    """A walk that survives up to 1.3 (bar 0.5, cap 4): 0.5 and 1.0 walk, 2.0 fails, then three
    bisections leave a bracket 1/8 wide around 1.3, the lower end walked."""
    walked, failed, tried = bench.search(lambda m: m <= 1.3, 0.5, 4.0, 3)
    assert [m for m, _ in tried][:3] == [0.5, 1.0, 2.0]
    assert walked <= 1.3 < failed and failed - walked == pytest.approx(1.0 / 8)
    assert all(ok == (m <= 1.3) for m, ok in tried)


def test_a_gait_that_fails_the_bar_is_bisected_below_it_and_one_that_walks_the_cap_says_so(bench):
    walked, failed, tried = bench.search(lambda m: m < 0.2, 0.5, 4.0, 2)
    assert (walked, failed) == (0.125, 0.25) and tried[0] == (0.5, False)
    walked, failed, tried = bench.search(lambda m: True, 0.1, 0.4, 3)
    assert (walked, failed) == (0.4, None) and [m for m, _ in tried] == [0.1, 0.2, 0.4]
    with pytest.raises(ValueError, match="bar"):
        bench.search(lambda m: True, 0.0, 1.0, 3)


def test_the_search_never_reports_a_magnitude_above_a_tried_failure(bench):
    """Not monotone (fails in (1.1, 1.6) and from 3): what is reported walked, every smaller tried
    magnitude walked too, and the reported failure is a tried one; an untried magnitude below it
    (1.3) fails: the limitation the module docstring states."""
    outcome = lambda m: not (1.1 < m < 1.6 or m >= 3.0)  # noqa: E731
    walked, failed, tried = bench.search(outcome, 0.5, 4.0, 3)
    assert (walked, failed) == (2.75, 3.0)
    assert outcome(walked) and not outcome(failed) and (failed, False) in tried
    assert all(ok for m, ok in tried if m <= walked) and not outcome(1.3)


def test_a_table_is_re_derived_from_the_recorded_walks(bench, tmp_path):
    """``--render``: each (gait, kind) search is replayed from its CSV rows, so the table of a
    merged CSV is the one the searches would print: here a push survived up to 1.3 N s (walks
    recorded as the search made them) gives the same result as the live search; a CSV missing a
    walk the replay needs is an error naming it."""
    import csv

    kind = "push + / 50 ms"
    unit, bar, cap, _, _ = bench.KINDS[kind]
    live = bench.search(lambda m: m <= 1.3, bar, cap, 3)
    rows = [{"gait": "gaits/kneed.json", "kind": kind, "magnitude": m, "steps": 20 if ok else 3, "fell": not ok,
             "failure": "" if ok else "slip:toe_left", "cot": 0.1, "power_ratio": 1.0, "max_friction_ratio": 0.5,
             "hops": 0, "wall_s": 1.0} for m, ok in live[2]]
    path = tmp_path / "largest.csv"
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    text = bench.render(path, 20, 3)
    assert (tmp_path / "largest.md").read_text() == text + "\n"
    r = bench.result_from_rows("gaits/kneed.json", kind, [dict(x) for x in rows], 20, 3)
    assert (r["walked"], r["failed"]) == live[:2] and r["failure"] == "3 slip:toe_left"
    assert bench.cell_text(r) in text
    with pytest.raises(ValueError, match="no recorded walk"):
        bench.result_from_rows("gaits/kneed.json", kind, rows[:-1], 20, 3)


def test_magnitudes_read_as_the_plants_mass_scale_newton_seconds_and_centimetres(bench):
    text = bench.magnitude_text
    assert text({"unit": "x", "kind": "lighter"}, 0.125) == "x0.875"
    assert text({"unit": "x", "kind": "heavier"}, 0.35) == "x1.35"
    assert text({"unit": "N s", "kind": "push + / 50 ms"}, 3.25) == "3.25 N s"
    assert text({"unit": "m", "kind": "step up"}, 0.0125) == "1.25 cm"


def test_the_figure_is_written_for_the_gaits_and_kinds_searched(bench, tmp_path):
    name, path = next(iter(bench.GAITS.items()))
    results = {(path, "lighter"): {"unit": "x", "kind": "lighter", "walked": 0.05, "failed": 0.0625},
               (path, "step up"): {"unit": "m", "kind": "step up", "walked": 0.08, "failed": None}}
    out = bench.figure([name], ["lighter", "step up"], results, tmp_path / "largest.png")
    assert out.is_file() and out.read_bytes()[:4] == b"\x89PNG"
