"""biped report: the index page, its files, missing inputs listed with their reasons, offline links.

The kneed report runs on the committed gait (figures, meshcat HTML, a one-step tracked walk:
about 5 s); the missing-input tests use empty folders and need no meshcat server. The Chromium
snapshot test is skipped where no browser is installed.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from biped.experiments.table1 import COLUMNS, REFERENCES, table
from biped.viz.report import ROBUSTNESS_FIGURES, build_report, find_track_record

ROOT = Path(__file__).resolve().parents[1]
GAITS = ROOT / "gaits"
BASELINE = ROOT / "bench" / "baseline"
BENCH = ROOT / "bench"


def links(index: Path) -> list[str]:
    """Every src / href of the page that is not an in-page anchor."""
    return [u for u in re.findall(r'(?:src|href)="([^"]*)"', index.read_text()) if not u.startswith("#")]


def assert_offline(index: Path) -> None:
    text = index.read_text()
    assert "http://" not in text and "https://" not in text and "//cdn" not in text
    for url in links(index):
        assert not Path(url).is_absolute() and ".." not in Path(url).parts, url
        assert (index.parent / url).is_file(), f"{url} is referenced but missing"


@pytest.fixture(scope="module")
def kneed_report(tmp_path_factory):
    """biped report --mechanisms kneed --no-snapshots --track-steps 1 (through the CLI)."""
    from biped.cli.main import main

    out = tmp_path_factory.mktemp("report")
    rc = main(["report", "--out", str(out), "--mechanisms", "kneed", "--no-snapshots", "--track-steps", "1",
               "--gaits", str(GAITS), "--baseline-dir", str(BASELINE), "--bench", str(BENCH)])
    assert rc == 0
    return out


def test_index_references_existing_files_and_holds_table_1(kneed_report):
    index = kneed_report / "index.html"
    assert_offline(index)
    text = index.read_text()
    rows = table(BASELINE, GAITS)
    for r in rows:  # every row, with the values computed from the same files
        assert f"<td>{r['mechanism']}</td>" in text
        assert f"<td>{r['paper COT']}</td>" in text
    kneed = next(r for r in rows if r["mechanism"] == "kneed")
    assert f"<td>{kneed['ours COT']}</td>" in text and kneed["ours COT"] == format(
        json.loads((GAITS / "kneed.json").read_text())["cot"], ".4g")
    assert len(rows) == 4 + len(REFERENCES) and all(f"<th>{c}</th>" in text for c in COLUMNS)
    assert (kneed_report / "table1.csv").read_text().splitlines()[0] == ",".join(COLUMNS)


def test_kneed_section_has_the_figures_animation_and_tracked_walk(kneed_report):
    urls = links(kneed_report / "index.html")
    for name in ("filmstrip", "stick_diagram", "torques", "thigh_phase_portrait", "ground_forces", "fig9",
                 "track_joints", "track_actuation", "track_power", "track_errors", "track_ground_forces",
                 "track_compute", "track_filmstrip"):
        url = f"kneed/kneed_{name}.png"
        assert url in urls, url
        img = mpimg.imread(kneed_report / url)
        assert img.ndim == 3 and min(img.shape[:2]) > 200
    assert "kneed/kneed_gait.html" in urls and "kneed/kneed_track.json" in urls
    # the tracked walk as a video: a GIF on the page, an MP4 linked; both decode
    import imageio.v3 as iio

    assert "kneed/kneed_track.gif" in urls and "kneed/kneed_track.mp4" in urls and "kneed/kneed_gait.gif" in urls
    gif = iio.imread(kneed_report / "kneed" / "kneed_track.gif", index=None)
    mp4 = iio.imread(kneed_report / "kneed" / "kneed_track.mp4", plugin="FFMPEG", index=None)
    assert gif.shape[0] > 10 and gif.shape[1:3] == (360, 640) and mp4.shape[1:3] == (540, 960)
    assert "<title>kneed gait" in (kneed_report / "kneed" / "kneed_gait.html").read_text()
    anim = (kneed_report / "kneed" / "kneed_gait.html").read_text()
    assert "set_animation" in anim and not re.search(r'src="https?://', anim)
    rec = json.loads((kneed_report / "kneed" / "kneed_track.json").read_text())
    assert rec["schema"] == "biped-track/1" and rec["summary"]["steps_asked"] == 1
    text = (kneed_report / "index.html").read_text()
    assert "meshcat snapshot</b>: not available: skipped (--no-snapshots)" in text
    assert "measured vs reference joints</b>: not available" not in text  # the record has ticks.q


def test_the_robustness_section_shows_the_committed_grids_and_links_their_tables(kneed_report):
    urls = links(kneed_report / "index.html")
    for key in ROBUSTNESS_FIGURES:
        name = key.replace("/", "_")
        assert f"robustness/{name}.png" in urls and f"robustness/{name}.md" in urls
        img = mpimg.imread(kneed_report / "robustness" / f"{name}.png")
        assert img.ndim == 3 and min(img.shape[:2]) > 200
        assert (kneed_report / "robustness" / f"{name}.md").read_text() == (BENCH / f"{key}.md").read_text()
    assert '<h2 id="robustness">robustness</h2>' in (kneed_report / "index.html").read_text()


def test_missing_inputs_are_listed_with_their_reasons(tmp_path):
    lines = []
    runs = tmp_path / "runs"
    runs.mkdir()
    bad = json.loads(json.dumps({"schema": "biped-track/1", "mechanism": "semi_compass", "joints": ["a"],
                                 "motors": ["a"], "toes": ["toe_left"], "summary": {"friction": 0.8},
                                 "ticks": {"t": [0.0]}}))
    (runs / "semi_compass_track.json").write_text(json.dumps(bad))
    rep = build_report(tmp_path / "out", mechanisms=["springy_shin", "semi_compass"], gaits=tmp_path / "no_gaits",
                       baseline_dir=tmp_path / "no_baseline", runs=runs, bench=tmp_path / "no_bench",
                       progress=lines.append)
    index = tmp_path / "out" / "index.html"
    assert_offline(index)
    text = index.read_text()
    for m in ("springy_shin", "semi_compass"):
        assert f"no gait file {tmp_path / 'no_gaits' / m}.json" in text
        assert f"no {tmp_path / 'no_baseline' / m}_progress.json" in text
    assert "no biped-track/1 record of springy_shin" in text
    assert "semi_compass_track.json: ticks.tick_us: required field is missing" in text  # bad file: the field named
    for key, (_, command) in ROBUSTNESS_FIGURES.items():  # the robustness grids: what writes each
        assert f"no {tmp_path / 'no_bench' / key}.png (write it with: {command})" in text
    assert len(rep.missing) == 2 * 5 + 3 and not any(s.artefacts for s in rep.sections)
    assert sum("] not available: " in s for s in lines) == 13 and lines[-1].endswith("(0 artefacts, 13 not available)")
    assert "not yet" in text  # Table 1 without inputs


def test_find_track_record_prefers_the_default_name(tmp_path):
    (tmp_path / "a.json").write_text('{"schema": "biped-track/1", "mechanism": "kneed", "ticks": {}}')
    (tmp_path / "b.json").write_text('{"schema": "biped-sim/1", "mechanism": "kneed"}')
    assert find_track_record(tmp_path, "kneed") == tmp_path / "a.json"
    assert find_track_record(tmp_path, "semi_compass") is None
    (tmp_path / "kneed_track.json").write_text("{}")
    assert find_track_record(tmp_path, "kneed") == tmp_path / "kneed_track.json"


def test_find_track_record_takes_files_and_folders_in_order(tmp_path):
    walk = tmp_path / "elsewhere" / "walk.json"
    walk.parent.mkdir()
    walk.write_text('{"schema": "biped-track/1", "mechanism": "semi_compass", "ticks": {}}')
    sim = tmp_path / "sim.json"
    sim.write_text('{"schema": "biped-sim/1", "mechanism": "semi_compass"}')
    folder = tmp_path / "runs"
    folder.mkdir()
    (folder / "x.json").write_text('{"schema": "biped-track/1", "mechanism": "kneed", "ticks": {}}')
    assert find_track_record([sim, walk, folder], "semi_compass") == walk
    assert find_track_record([sim, walk, folder], "kneed") == folder / "x.json"
    assert find_track_record([sim, tmp_path / "missing"], "kneed") is None


def test_cli_bad_input_exits_2(tmp_path, capsys):
    from biped.cli.main import main

    assert main(["report", "--out", str(tmp_path), "--runs", str(tmp_path / "nope")]) == 2
    assert "--runs" in capsys.readouterr().err
    assert main(["report", "--out", str(tmp_path), "--runs", str(tmp_path), "--track-steps", "2"]) == 2


def test_snapshot_in_the_report(tmp_path):
    from biped.viz.snapshot import find_chromium

    if find_chromium() is None:
        pytest.skip("no Chromium (/usr/bin/chromium; Debian: apt-get install chromium): the report's PNG snapshot "
                    "cannot be rendered here")
    rep = build_report(tmp_path, mechanisms=["semi_compass"], gaits=GAITS, baseline_dir=tmp_path / "none",
                       runs=None, progress=lambda s: None)
    snap = tmp_path / "semi_compass" / "semi_compass_snapshot.png"
    assert "semi_compass/semi_compass_snapshot.png" in links(tmp_path / "index.html")
    img = mpimg.imread(snap)
    assert img.shape[:2] == (540, 960)
    # the robot is drawn: the legs are saturated blue / red pixels, unlike the grey background and ground
    rgb = img[..., :3]
    sat = rgb.max(axis=2) - rgb.min(axis=2)
    assert (sat > 0.4).mean() > 0.005
    assert not any(m.what == "meshcat snapshot" for s in rep.sections for m in s.missing)


def test_gait_ground_forces_from_the_phase_dynamics():
    from biped.dynamics.model import load_model
    from biped.viz.gait_forces import needs_forces, with_ground_forces
    from biped.viz.trajectory import motion_from_dict

    bm = load_model("kneed")
    g = json.loads((GAITS / "kneed.json").read_text())
    assert needs_forces(g)
    out = with_ground_forces(bm, g)
    assert not needs_forces(out) and needs_forces(g)  # a copy; the input is untouched
    assert out["phases"][0]["rows"][:2] == ["toe_left.x", "toe_left.z"]
    m = motion_from_dict(out)
    fz = m.forces["toe_left"][m.contact["toe_left"], 1]
    assert fz.min() > -1e-6 and 20.0 < fz.max() < 200.0  # pushing, of the order of the weight (40 N)
    single = m.t < g["phases"][0]["t"][-1] - 1e-9
    ratio = np.abs(m.forces["toe_left"][single, 0]) / m.forces["toe_left"][single, 1]
    assert ratio.max() <= bm.friction  # inside the cone, as the NLP's path constraints require
    bad = dict(g, joints=g["joints"][::-1])
    with pytest.raises(ValueError, match="joints"):
        with_ground_forces(bm, bad, "g.json")
