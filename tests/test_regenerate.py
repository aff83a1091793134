"""The regeneration bench's pieces: the script's lines parsed as the shell would, the comparison."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from biped.control.formats.gait import read_gait
from biped.experiments.regenerate import compare_gaits, option, script_lines
from biped.robots.paths import committed_gait

ROOT = Path(__file__).resolve().parents[1]


def test_script_lines_joins_continuations_and_skips_comments(tmp_path):
    script = tmp_path / "make.sh"
    script.write_text("#!/bin/sh\nset -e\n# a comment: biped optimize --out no.json\n"
                      "biped optimize --mechanism kneed --out gaits/a.json --force\n"
                      "biped optimize --mechanism kneed --warm-start gaits/a.json \\\n"
                      "    --stages min_cot,refine --out 'gaits/b c.json' --force  # trailing comment\n"
                      "echo done\n")
    lines = script_lines(script)
    assert lines == [["--mechanism", "kneed", "--out", "gaits/a.json", "--force"],
                     ["--mechanism", "kneed", "--warm-start", "gaits/a.json", "--stages", "min_cot,refine",
                      "--out", "gaits/b c.json", "--force"]]
    assert option(lines[1], "--warm-start") == "gaits/a.json" and option(lines[1], "--clearance") is None


def test_a_line_without_out_is_an_error(tmp_path):
    script = tmp_path / "make.sh"
    script.write_text("biped optimize --mechanism kneed\n")
    with pytest.raises(ValueError, match="without --out"):
        script_lines(script)


def test_every_line_of_make_gaits_names_a_committed_file():
    lines = script_lines(ROOT / "scripts" / "make_gaits.sh")
    assert len(lines) >= 4
    for args in lines:
        assert (ROOT / option(args, "--out")).is_file()


def test_compare_gaits_tells_a_copy_from_a_changed_gait():
    g = read_gait(committed_gait("semi_compass"))
    same = compare_gaits(g, copy.deepcopy(g))
    assert same["reproduces"] and same["cot_rel"] == 0 and same["max_sample_diff"] == 0
    moved = copy.deepcopy(g)
    moved.phases[0].q[3, 2] += 1e-3
    diff = compare_gaits(moved, g)
    assert not diff["reproduces"] and diff["max_sample_diff"] == pytest.approx(1e-3)
    fewer = copy.deepcopy(g)
    ph = fewer.phases[0]
    ph.t, ph.q, ph.v, ph.tau = ph.t[:-1], ph.q[:-1], ph.v[:-1], ph.tau[:-1]
    short = compare_gaits(fewer, g)
    assert not short["same_phases"] and short["max_sample_diff"] is None and not short["reproduces"]
    cheaper = copy.deepcopy(g)
    cheaper.cot = g.cot * (1 - 1e-4)
    assert not compare_gaits(cheaper, g)["reproduces"]
    assert np.isfinite(compare_gaits(cheaper, g)["cot_rel"])
