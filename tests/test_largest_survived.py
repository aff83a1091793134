"""bench/largest_survived.py: the bracketing search on walks with a known outcome."""

import importlib.util
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "bench"


@pytest.fixture(scope="module")
def bench():
    sys.path.insert(0, str(BENCH))  # it imports its sibling robustness.py
    try:
        spec = importlib.util.spec_from_file_location("largest_survived", BENCH / "largest_survived.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.path.remove(str(BENCH))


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
