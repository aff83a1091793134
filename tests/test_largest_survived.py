"""experiments/largest_survived.py (bench/largest_survived.py's search): the bracketing search on walks
with a known outcome; the resumable run of the searches."""

import numpy as np
import pytest

from biped.experiments import largest_survived as largest


def test_the_search_brackets_a_threshold_to_the_requested_width():
    """A walk that survives up to 1.3 (bar 0.5, cap 4): 0.5 and 1.0 walk, 2.0 fails, then three
    bisections leave a bracket 1/8 wide around 1.3, the lower end walked."""
    walked, failed, tried = largest.search(lambda m: m <= 1.3, 0.5, 4.0, 3)
    assert [m for m, _ in tried][:3] == [0.5, 1.0, 2.0]
    assert walked <= 1.3 < failed and failed - walked == pytest.approx(1.0 / 8)
    assert all(ok == (m <= 1.3) for m, ok in tried)


def test_a_gait_that_fails_the_bar_is_bisected_below_it_and_one_that_walks_the_cap_says_so():
    walked, failed, tried = largest.search(lambda m: m < 0.2, 0.5, 4.0, 2)
    assert (walked, failed) == (0.125, 0.25) and tried[0] == (0.5, False)
    walked, failed, tried = largest.search(lambda m: True, 0.1, 0.4, 3)
    assert (walked, failed) == (0.4, None) and [m for m, _ in tried] == [0.1, 0.2, 0.4]
    with pytest.raises(ValueError, match="bar"):
        largest.search(lambda m: True, 0.0, 1.0, 3)


def test_the_search_never_reports_a_magnitude_above_a_tried_failure():
    """Not monotone (fails in (1.1, 1.6) and from 3): what is reported walked, every smaller tried
    magnitude walked too, and the reported failure is a tried one; an untried magnitude below it
    (1.3) fails: the limitation the module docstring states."""
    outcome = lambda m: not (1.1 < m < 1.6 or m >= 3.0)  # noqa: E731
    walked, failed, tried = largest.search(outcome, 0.5, 4.0, 3)
    assert (walked, failed) == (2.75, 3.0)
    assert outcome(walked) and not outcome(failed) and (failed, False) in tried
    assert all(ok for m, ok in tried if m <= walked) and not outcome(1.3)


def test_a_table_is_re_derived_from_the_recorded_walks(tmp_path):
    """``--render``: each (gait, kind) search is replayed from its CSV rows, so the table of a
    merged CSV is the one the searches would print: here a push survived up to 1.3 N s (walks
    recorded as the search made them) gives the same result as the live search; a CSV missing a
    walk the replay needs is an error naming it."""
    import csv

    kind = "push + / 50 ms"
    unit, bar, cap, _, _ = largest.KINDS[kind]
    live = largest.search(lambda m: m <= 1.3, bar, cap, 3)
    rows = [{"gait": "gaits/kneed.json", "kind": kind, "magnitude": m, "steps": 20 if ok else 3, "fell": not ok,
             "failure": "" if ok else "slip:toe_left", "cot": 0.1, "power_ratio": 1.0, "max_friction_ratio": 0.5,
             "hops": 0, "wall_s": 1.0} for m, ok in live[2]]
    path = tmp_path / "largest.csv"
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    text = largest.render(path, 20, 3)
    assert (tmp_path / "largest.md").read_text() == text + "\n"
    r = largest.result_from_rows("gaits/kneed.json", kind, [dict(x) for x in rows], 20, 3)
    assert (r["walked"], r["failed"]) == live[:2] and r["failure"] == "3 slip:toe_left"
    assert largest.cell_text(r) in text
    with pytest.raises(ValueError, match="no recorded walk"):
        largest.result_from_rows("gaits/kneed.json", kind, rows[:-1], 20, 3)


def test_magnitudes_read_as_the_plants_mass_scale_newton_seconds_and_centimetres():
    text = largest.magnitude_text
    assert text({"unit": "x", "kind": "lighter"}, 0.125) == "x0.875"
    assert text({"unit": "x", "kind": "heavier"}, 0.35) == "x1.35"
    assert text({"unit": "N s", "kind": "push + / 50 ms"}, 3.25) == "3.25 N s"
    assert text({"unit": "m", "kind": "step up"}, 0.0125) == "1.25 cm"


def test_the_figure_grid_is_each_searchs_largest_walked_over_the_bar_and_the_png_is_written(tmp_path):
    from biped.viz.robustness_figure import robustness_figure

    name, path = next(iter(largest.GAITS.items()))
    results = {(path, "lighter"): {"unit": "x", "kind": "lighter", "walked": 0.05, "failed": 0.0625},
               (path, "step up"): {"unit": "m", "kind": "step up", "walked": 0.08, "failed": None}}
    frac, labels = largest.figure_grid([name, "kneed steep"], ["lighter", "step up"], results)
    assert frac[:, 0].tolist() == [0.5, 1.0] and np.isnan(frac[:, 1]).all()  # capped at 1; not searched
    assert [row[0] for row in labels] == ["x0.95", ">= 8 cm"]
    out = robustness_figure(frac, labels, ["lighter", "step up"], [name, "kneed steep"], tmp_path / "largest.png",
                            largest.FIGURE_TITLE)
    assert out.is_file() and out.read_bytes()[:4] == b"\x89PNG"


def _threshold_walk(limits: dict, calls: list):
    """A fake walk (:func:`largest.walk_magnitude`'s signature): walks up to ``limits[kind]``."""
    def walk(gait_path, kind, magnitude, steps):
        calls.append((gait_path, kind, magnitude))
        ok = magnitude <= limits[kind]
        return {"gait": gait_path, "kind": kind, "magnitude": magnitude, "steps": steps if ok else 3,
                "fell": not ok, "failure": "" if ok else "slip:toe_left", "cot": 0.1 if ok else None,
                "power_ratio": 1.0, "max_friction_ratio": 0.5, "hops": 0, "wall_s": 1.0}
    return walk


def test_the_searches_write_each_walk_as_it_returns_and_a_rerun_walks_only_the_rest(tmp_path):
    """On a thread pool with a fake walk: the searches give the live search's results, the CSV holds
    every walk grouped by search in the order walked; cut after a few walks (an interrupted run),
    the rerun replays the recorded walks and walks only the missing ones, to the same file; a
    complete rerun walks nothing; other steps are refused unless fresh."""
    import csv
    from concurrent.futures import ThreadPoolExecutor

    limits = {"push + / 50 ms": 1.3, "step up": 0.02}
    gaits = ["gaits/kneed.json", "gaits/semi_compass.json"]
    out = tmp_path / "largest.csv"
    calls: list = []
    with ThreadPoolExecutor(2) as pool:
        res = largest.run_searches(pool, gaits, list(limits), out, bisections=3, progress=None,
                                   walk=_threshold_walk(limits, calls))
    for (path, kind), r in res.items():
        _, bar, cap, _, _ = largest.KINDS[kind]
        live = largest.search(lambda m: m <= limits[kind], bar, cap, 3)
        assert (r["walked"], r["failed"]) == live[:2] and [float(w["magnitude"]) for w in r["walks"]] == [
            m for m, _ in live[2]]
    full = out.read_text()
    rows = list(csv.DictReader(full.splitlines()))
    assert list(rows[0]) == largest.FIELDS and len(rows) == len(calls)
    assert [(r["gait"], r["kind"]) for r in rows] == sorted(
        [(r["gait"], r["kind"]) for r in rows], key=lambda gk: (list(limits).index(gk[1]), gaits.index(gk[0])))
    assert largest.render(out, 20, 3) == largest.table(["kneed", "semi_compass"], list(limits), res)

    lines = full.splitlines(keepends=True)
    out.write_text("".join(lines[:4]))  # the header and three walks
    again: list = []
    with ThreadPoolExecutor(2) as pool:
        res2 = largest.run_searches(pool, gaits, list(limits), out, bisections=3, progress=None,
                                    walk=_threshold_walk(limits, again))
    assert len(again) == len(calls) - 3 and out.read_text() == full
    assert {k: (r["walked"], r["failed"]) for k, r in res2.items()} == {
        k: (r["walked"], r["failed"]) for k, r in res.items()}
    with ThreadPoolExecutor(1) as pool:
        largest.run_searches(pool, gaits, list(limits), out, progress=None, walk=_threshold_walk(limits, none := []))
        assert none == []
        with pytest.raises(ValueError, match="another steps"):
            largest.run_searches(pool, gaits, list(limits), out, steps=10, progress=None,
                                 walk=_threshold_walk(limits, []))
        largest.run_searches(pool, gaits[:1], ["step up"], out, steps=10, fresh=True, progress=None,
                             walk=_threshold_walk(limits, fresh := []))
    assert len(fresh) == len(list(csv.DictReader(out.read_text().splitlines())))
