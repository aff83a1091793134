"""``biped report``: every figure, animation and table of the project in one folder with an index page.

:func:`build_report` writes into ``out``:

- ``index.html`` (rendered by :mod:`biped.viz.report_html`): Table 1 (the paper, the paper's
  method on our models, our gaits; rows from :mod:`biped.experiments.table1`), then one section per
  mechanism, then the list of everything that is *not available* and why;
- ``table1.md``, ``table1.csv``: the same table as files;
- ``<mechanism>/``: the paper-style figures of the mechanism's gait file
  (:func:`biped.viz.figures.write_all`: stick diagram, torques, thigh phase portrait, ground
  forces; a gait file without ``forces`` gets them from the phase dynamics,
  :mod:`biped.viz.gait_forces`), its meshcat animation as one self-contained HTML file
  (:meth:`biped.viz.meshcat_view.RobotScene.write_html`) and a PNG snapshot of mid-step
  (:func:`biped.viz.snapshot.snapshot`, headless Chromium), the paper's Fig. 9 from the
  baseline's ``<mechanism>_progress.json`` (:mod:`biped.viz.progress_figure`), and the figures of a
  tracked walk (:mod:`biped.viz.tracking_figures`) with a copy of its run record;
- ``robustness/``: copies of the robustness benches' committed grids and tables
  (:data:`ROBUSTNESS_FIGURES`, from ``bench/``: ``bench/robustness.py``, ``bench/largest_survived.py``),
  shown as the page's last section.

Inputs, per mechanism: ``<gaits>/<mechanism>.json``, ``<baseline_dir>/<mechanism>_progress.json``
and a ``biped-track/1`` run record: run here with ``track_steps`` steps (needs the gait), else
``<runs>/<mechanism>_track.json``, else the first (by name) ``biped-track/1`` record of that
mechanism in ``runs``. A missing or unusable input becomes a :class:`Missing` entry with its
reason, shown on the page; nothing is dropped silently. Every link of the page is relative and
every image is a file next to it; nothing is fetched from the network.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

from biped.experiments import table1
from biped.robots.generate import MECHANISMS


def _copy(src, dst) -> Path:
    """Copy a file atomically (:func:`biped.control.formats.jsonio.write_bytes_atomic`)."""
    from biped.control.formats.jsonio import write_bytes_atomic

    return write_bytes_atomic(dst, Path(src).read_bytes())


GAIT_FIGURES = {  # file suffix of biped.viz.figures.write_all -> title on the page
    "stick_diagram": "Stick diagram of one step with the CoM path (paper Figs. 10, 12, 14, 16)",
    "torques": "Motor torques over the step (paper Figs. 8, 13, 15)",
    "thigh_phase_portrait": "Thigh phase portrait (paper Fig. 11)",
    "ground_forces": "Ground forces against the friction cone",
}
GAIT_FIGURES = {"filmstrip": "The step as overlaid instants (side view): the CoM path, footsteps and ground forces",
                **GAIT_FIGURES}
TRACK_FIGURES = {  # file suffix of biped.viz.tracking_figures.write_all -> title
    "track_joints": "Tracked walk: measured vs reference joints",
    "track_actuation": "Tracked walk: motor torques and rates against their limits",
    "track_power": "Tracked walk: motor power and the cost of transport of each step",
    "track_errors": "Tracked walk: tracking errors",
    "track_ground_forces": "Tracked walk: ground forces against the friction cone",
    "track_compute": "Tracked walk: per-tick compute time (targets: median 100 \u00b5s, p99 300 \u00b5s)",
}

# the robustness benches' committed grids, relative to the bench folder -> (title, the command that writes it)
ROBUSTNESS_FIGURES = {
    "robustness/repeats/robustness": ("Robustness: every gait under the bar's disturbances, 3 walks per cell with "
                                      "10 \u00b5m measurement noise",
                                      "python bench/robustness.py --repeats 3 --noise 1e-5 "
                                      "--out bench/robustness/repeats"),
    "robustness/range/robustness": ("Robustness beyond the bar: larger mass errors and pushes, one walk per cell",
                                    "python bench/robustness.py --cells range --out bench/robustness/range"),
    "largest_survived/largest": ("The largest disturbance each gait walks (green: the bar or more)",
                                 "python bench/largest_survived.py"),
}


@dataclass(frozen=True)
class Artefact:
    """A file of the report: ``path`` relative to the report folder; ``kind`` image, page or data."""

    title: str
    path: str
    kind: str = "image"
    note: str = ""


@dataclass(frozen=True)
class Missing:
    what: str
    reason: str


@dataclass
class Section:
    """One mechanism: its key figures (label, value with units), artefacts and missing items."""

    mechanism: str
    facts: list[tuple[str, str]] = field(default_factory=list)
    artefacts: list[Artefact] = field(default_factory=list)
    missing: list[Missing] = field(default_factory=list)


@dataclass
class Report:
    out: Path
    rows: list[dict]
    sections: list[Section]
    inputs: dict[str, str]  # input folder -> path as given
    machine: str = ""  # cores and load average while the report was built (context for the timings)

    @property
    def missing(self) -> list[tuple[str, Missing]]:
        return [(s.mechanism, m) for s in self.sections for m in s.missing]


# ---------------------------------------------------------------- finding inputs
_SCHEMA = re.compile(r'"schema"\s*:\s*"([^"]*)"')
_MECH = re.compile(r'"mechanism"\s*:\s*"([^"]*)"')


def _peek(path: Path, n: int = 4096) -> tuple[str | None, str | None]:
    """(schema, mechanism) from the first bytes of a JSON record (both are top-level keys written first)."""
    try:
        with open(path, "r", errors="replace") as f:
            head = f.read(n)
    except OSError:
        return None, None
    s, m = _SCHEMA.search(head), _MECH.search(head)
    return (s.group(1) if s else None), (m.group(1) if m else None)


def find_track_record(runs: Path | Sequence[Path], mechanism: str) -> Path | None:
    """The tracked walk of a mechanism among ``runs`` (files or folders, in the order given): a
    file that is a ``biped-track/1`` record of it; in a folder ``<mechanism>_track.json``, else the
    first (by name) ``biped-track/1`` JSON of that mechanism."""
    from biped.viz.tracking_figures import TRACK_SCHEMA

    for entry in ([runs] if isinstance(runs, (str, Path)) else list(runs)):
        entry = Path(entry)
        if entry.is_file():
            if _peek(entry) == (TRACK_SCHEMA, mechanism):
                return entry
            continue
        if not entry.is_dir():
            continue
        preferred = entry / f"{mechanism}_track.json"
        if preferred.is_file():  # by its name (an unusable one is reported as such)
            return preferred
        for path in sorted(entry.glob("*.json")):
            if _peek(path) == (TRACK_SCHEMA, mechanism):
                return path
    return None


# ---------------------------------------------------------------- building
class _Builder:
    def __init__(self, out: Path, params_file: Path | None, progress: Callable[[str], None], snapshots: bool,
                 fps: float):
        from biped.robots.params import load_params

        self.out, self.progress, self.snapshots, self.fps = out, progress, snapshots, fps
        self.params_file, self.params = params_file, load_params(params_file)

    def rel(self, path: Path) -> str:
        return Path(path).resolve().relative_to(self.out.resolve()).as_posix()

    def add(self, sec: Section, title: str, path: Path, kind: str = "image", note: str = "") -> None:
        sec.artefacts.append(Artefact(title, self.rel(path), kind, note))
        self.progress(f"[{sec.mechanism}] {title.split(' (')[0]}: {self.out / self.rel(path)}")

    def miss(self, sec: Section, what: str, reason: str) -> None:
        sec.missing.append(Missing(what, reason))
        self.progress(f"[{sec.mechanism}] not available: {what}: {reason}")

    # ---- gait: figures, animation, snapshot
    def gait(self, sec: Section, gait_path: Path, folder: Path) -> None:
        from biped.dynamics.model import load_model
        from biped.viz.figures import model_for, write_all
        from biped.viz.gait_forces import with_gait_forces
        from biped.viz.trajectory import load_motion

        m = sec.mechanism
        if not gait_path.is_file():
            reason = f"no gait file {gait_path} (write it with: biped optimize --mechanism {m})"
            for what in ("gait figures", "meshcat animation", "meshcat snapshot"):
                self.miss(sec, what, reason)
            return
        try:
            motion = load_motion(gait_path)  # validates the file (errors name the field)
            if motion.mechanism != m:
                raise ValueError(f"{gait_path}: a {motion.mechanism} gait, not {m}")
            bm = model_for(motion, load_model(m, self.params))
            g = json.loads(gait_path.read_text())
            motion = with_gait_forces(motion, bm, gait_path)  # for the ground-force figure and arrows
        except ValueError as exc:
            for what in ("gait figures", "meshcat animation", "meshcat snapshot"):
                self.miss(sec, what, str(exc))
            return
        sec.facts += [("gait file", str(gait_path)), ("COT (Eq. 12)", f"{g['cot']:.4f}"),
                      ("periodicity error", f"{g['error']:.2e}"), ("speed", f"{g['velocity']:.3f} m/s"),
                      ("stride", f"{g['stride']:.4f} m"), ("period", f"{g['period']:.4f} s")]
        try:
            paths = write_all(motion, folder, bm=bm)
        except ValueError as exc:
            self.miss(sec, "gait figures", str(exc))
            paths = []
        for p in paths:
            key = p.stem[len(m) + 1:]
            self.add(sec, GAIT_FIGURES.get(key, key.replace("_", " ")), p)
        try:
            from biped.viz import side_view

            gif, n = side_view.video(bm, motion, folder / f"{m}_gait.gif", fps=25.0, speed=0.5, size=(640, 360))
            self.add(sec, f"The gait's step in the side view, half speed, looping ({n} frames, GIF)", gif, "video")
        except (OSError, RuntimeError, ValueError) as exc:
            self.miss(sec, "gait video", f"{type(exc).__name__}: {exc}")
        self.meshcat(sec, motion, bm, folder)

    def meshcat(self, sec: Section, motion, bm, folder: Path) -> None:
        from biped.viz.meshcat_view import RobotScene
        from biped.viz.snapshot import SnapshotError, find_chromium, snapshot

        m = sec.mechanism
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its server URL
                scene = RobotScene(bm, timeout=60.0)
        except Exception as exc:  # noqa: BLE001 - any failure to start the viewer is reported on the page
            reason = f"the meshcat server did not start ({type(exc).__name__}: {exc})"
            self.miss(sec, "meshcat animation", reason)
            self.miss(sec, "meshcat snapshot", reason)
            return
        with scene:
            html = scene.write_html(folder / f"{m}_gait.html", motion, fps=self.fps)
            self.add(sec, "Animated 3D view of the gait (meshcat, self-contained HTML, opens offline)", html, "page",
                     f"{motion.duration:.3f} s, looping; play / pause, a time slider and the speed at the bottom")
            if not self.snapshots:
                self.miss(sec, "meshcat snapshot", "skipped (--no-snapshots)")
                return
            if find_chromium() is None:
                self.miss(sec, "meshcat snapshot", "chromium not found (Debian: apt-get install chromium; "
                                                   "or set BIPED_CHROMIUM)")
                return
            t = float(motion.t[0]) + 0.5 * motion.duration
            try:
                png = snapshot(scene, folder / f"{m}_snapshot.png", motion, t=t)
            except SnapshotError as exc:
                self.miss(sec, "meshcat snapshot", str(exc))
                return
            self.add(sec, f"Snapshot at mid-step, t = {t:.3f} s (headless Chromium)", png)

    # ---- the robustness benches' grids
    def robustness(self, sec: Section, bench: Path) -> None:
        """Copy each committed robustness grid (PNG) and its table (markdown) into ``robustness/``."""
        folder = self.out / "robustness"
        for key, (title, command) in ROBUSTNESS_FIGURES.items():
            png, md = bench / f"{key}.png", bench / f"{key}.md"
            if not png.is_file():
                self.miss(sec, title, f"no {png} (write it with: {command})")
                continue
            name = key.replace("/", "_")
            folder.mkdir(parents=True, exist_ok=True)
            self.add(sec, title, _copy(png, folder / f"{name}.png"))
            if md.is_file():
                self.add(sec, f"{title}: the table", _copy(md, folder / f"{name}.md"), "data")
            else:
                self.miss(sec, f"{title}: the table", f"no {md} (write it with: {command})")

    # ---- baseline: Fig. 9
    def progress_figure(self, sec: Section, path: Path | None, folder: Path) -> None:
        from biped.viz.progress_figure import write_progress_png

        m = sec.mechanism
        if path is None:
            self.miss(sec, "Fig. 9 (paper's method, successive runs)",
                      "no baseline folder (the package is not a source checkout: give --baseline-dir DIR)")
            return
        if not path.is_file():
            self.miss(sec, "Fig. 9 (paper's method, successive runs)",
                      f"no {path} (write it with: biped baseline --mechanism {m})")
            return
        try:
            doc = json.loads(path.read_text())
            runs = doc["runs"]
            png = write_progress_png(runs, folder / f"{m}_fig9.png",
                                     title=f"{m}: paper's method, successive optimizations")
        except (ValueError, KeyError, TypeError) as exc:
            self.miss(sec, "Fig. 9 (paper's method, successive runs)", f"{path}: unusable: {exc}")
            return
        fin = doc.get("final")
        sec.facts.append(("paper's method (baseline)", (
            f"COT {fin['cot']:.4f}, error {fin['error']:.3g}, {fin['speed']:.3f} m/s" if fin
            else "no completed step") + f" after {len(runs) - 1} runs, {doc.get('wall_time', float('nan')):.0f} s"))
        self.add(sec, "Fig. 9: error, COT and speed over the successive runs of the paper's method", png)

    # ---- tracked walk
    def tracking(self, sec: Section, record: Path | None, reason: str, folder: Path) -> None:
        from biped.viz.tracking_figures import load_track, missing_figures, write_all

        what = "tracked-walk figures"
        if record is None:
            self.miss(sec, what, reason)
            return
        try:
            run = load_track(record)
            if run.mechanism != sec.mechanism:
                raise ValueError(f"{record}: a {run.mechanism} run, not {sec.mechanism}")
        except ValueError as exc:
            self.miss(sec, what, str(exc))
            return
        copy = folder / f"{sec.mechanism}_track.json"
        if Path(record).resolve() != copy.resolve():
            _copy(record, copy)
        s = run.summary or {}
        sec.facts += _track_facts(s, record)
        self.track_video(sec, copy, folder)
        for p in write_all(copy, folder):
            key = p.stem[len(sec.mechanism) + 1:]
            self.add(sec, TRACK_FIGURES.get(key, key), p)
        for key, why in missing_figures(copy).items():
            self.miss(sec, TRACK_FIGURES.get(key, key), why)
        self.add(sec, "Run record of the tracked walk (biped-track/1 JSON)", copy, "data")

    def track_video(self, sec: Section, record: Path, folder: Path) -> None:
        """The tracked walk in the side view following the hip: an MP4 (real time) and a GIF (half
        speed, shown on the page), and a filmstrip of its second step."""
        from biped.dynamics.model import load_model
        from biped.viz import side_view
        from biped.viz.figures import model_for
        from biped.viz.trajectory import load_motion

        m = sec.mechanism
        try:
            motion = load_motion(record)
            bm = model_for(motion, load_model(m, self.params))
        except ValueError as exc:
            self.miss(sec, "tracked-walk video", str(exc))
            return
        try:
            gif, n = side_view.video(bm, motion, folder / f"{m}_track.gif", fps=25.0, speed=0.5, size=(640, 360))
            self.add(sec, f"The tracked walk, side view following the hip, half speed ({n} frames, GIF)", gif,
                     "video")
            mp4, n = side_view.video(bm, motion, folder / f"{m}_track.mp4", fps=30.0, speed=1.0, size=(960, 540))
            self.add(sec, "The tracked walk as an MP4 video (real time, H.264)", mp4, "page",
                     f"{motion.duration:.3f} s, {n} frames")
            steps = 1 if len(motion) > 1 else 0
            try:
                window = side_view.step_window(motion, steps)
            except ValueError:
                window = side_view.step_window(motion, 0)
            strip = side_view.filmstrip(bm, motion, folder / f"{m}_track_filmstrip.png", t_range=window)
            self.add(sec, f"Tracked walk: one step ({window[0]:.3f} s to {window[1]:.3f} s) as overlaid instants",
                     strip)
        except (OSError, RuntimeError, ValueError) as exc:
            self.miss(sec, "tracked-walk video", f"{type(exc).__name__}: {exc}")

    def run_track(self, sec: Section, gait_path: Path, steps: int, folder: Path) -> tuple[Path | None, str]:
        """``biped track`` in a fresh Python process (so its tick timing is not disturbed by this one's heap)."""
        m = sec.mechanism
        if not gait_path.is_file():
            return None, f"--track-steps {steps}: no gait file {gait_path} to track"
        out = folder / f"{m}_track.json"
        cmd = [sys.executable, "-m", "biped.cli.main", "track", "--mechanism", m, "--gait", str(gait_path),
               "--steps", str(steps), "--out", str(out)]
        if self.params_file is not None:
            cmd += ["--params", str(self.params_file)]
        self.progress(f"[{m}] biped track --mechanism {m} --gait {gait_path} --steps {steps} ...")
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        tail = []
        for line in proc.stdout:
            tail = (tail + [line.rstrip()])[-3:]
            self.progress(f"[{m}]   {line.rstrip()}")
        rc = proc.wait()
        if rc not in (0, 1) or not out.is_file():  # 1: the robot fell, the record is still written
            return None, f"biped track exited {rc} without a record: " + " | ".join(tail)
        return out, ""


def _machine() -> str:
    cores = os.cpu_count() or 0
    try:
        load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return f"{cores} cores"
    return f"{cores} cores, load average {load} (1, 5, 15 min) when the page was written"


def _track_facts(s: dict, record: Path) -> list[tuple[str, str]]:
    def num(key, fmt):
        v = s.get(key)
        return format(v, fmt) if isinstance(v, (int, float)) else "n/a"

    walked = f"{s.get('steps_completed', '?')} / {s.get('steps_asked', '?')} steps"
    if s.get("fell"):
        f = s.get("failure") or {}
        walked += f", FELL: {f.get('name', '?')} at t = {f.get('t', float('nan')):.4f} s ({f.get('message', '')})"
    return [
        ("tracked walk", f"{walked}; {num('distance', '.3f')} m in {num('duration', '.3f')} s, "
                         f"{num('speed', '.3f')} m/s (record {record})"),
        ("tracked COT", f"{num('cot', '.4f')} (gait {num('gait_cot', '.4f')}); max |f_x|/f_z "
                        f"{num('max_friction_ratio', '.3f')} (\u03bc {num('friction', 'g')})"),
        ("per-tick compute", f"median {num('tick_us_p50', '.1f')} \u00b5s, p99 {num('tick_us_p99', '.1f')} \u00b5s; "
                             f"QP solve median {num('qp_solve_us_p50', '.1f')} \u00b5s, "
                             f"p99 {num('qp_solve_us_p99', '.1f')} \u00b5s; "
                             f"QP failures {s.get('qp_failures', 'n/a')}"),
    ]


def build_report(out: str | Path, mechanisms: Sequence[str] = MECHANISMS, gaits: str | Path | None = None,
                 baseline_dir: str | Path | None = None, runs: str | Path | None = "runs",
                 bench: str | Path | bool | None = True,
                 track_steps: int | None = None, snapshots: bool = True, params: str | Path | None = None,
                 fps: float = 60.0,
                 progress: Callable[[str], None] = print) -> Report:
    """Build the report folder ``out`` (see the module docstring) and return what it holds.

    ``gaits`` is the folder of the gait files (default: the committed gaits, :func:`biped.robots.paths.gaits_dir`);
    ``baseline_dir`` that of the baseline's progress files (default: the repository's
    ``bench/baseline`` when the package runs from a source checkout, :func:`biped.robots.paths.bench_dir`;
    else none, listed as not available). ``runs`` is searched for tracking records (None: do not
    look; a relative path is the working directory's); ``track_steps`` runs a fresh ``biped track``
    of that many steps per mechanism instead (in a child process). ``bench`` is the folder whose
    robustness grids (:data:`ROBUSTNESS_FIGURES`) make the last section (True: the repository's
    ``bench/``, as ``baseline_dir``; None or False: no such section). ``params`` is a robot parameter file
    (default TARMER). Writes ``out/index.html`` last.
    """
    from biped.viz.report_html import render

    unknown = [m for m in mechanisms if m not in MECHANISMS]
    if unknown:
        raise ValueError(f"unknown mechanism {unknown[0]!r}; mechanisms are {', '.join(MECHANISMS)}")
    if track_steps is not None and track_steps < 1:
        raise ValueError(f"--track-steps must be >= 1, got {track_steps}")
    from biped.robots.paths import bench_dir, gaits_dir

    committed_bench = bench_dir()
    if baseline_dir is None and committed_bench is not None:
        baseline_dir = committed_bench / "baseline"
    if bench is True:
        bench = committed_bench
    elif bench is False:
        bench = None
    out, gaits = Path(out), Path(gaits) if gaits is not None else gaits_dir()
    baseline_dir = Path(baseline_dir) if baseline_dir is not None else None
    if runs is not None:
        runs = [Path(runs)] if isinstance(runs, (str, Path)) else [Path(r) for r in runs]
    out.mkdir(parents=True, exist_ok=True)
    b = _Builder(out, Path(params) if params is not None else None, progress, snapshots, fps)

    rows = table1.table(baseline_dir, gaits)  # no run_missing: a missing baseline stays "not yet"
    from biped.control.formats.jsonio import write_text_atomic

    write_text_atomic(out / "table1.md", table1.markdown(rows))
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=table1.COLUMNS)
    w.writeheader()
    w.writerows(rows)
    write_text_atomic(out / "table1.csv", buf.getvalue())
    progress(f"[table 1] {out / 'table1.md'}, {out / 'table1.csv'}")

    sections = []
    for m in mechanisms:
        sec = Section(m)
        folder = out / m
        folder.mkdir(parents=True, exist_ok=True)
        gait_path = gaits / f"{m}.json"
        b.gait(sec, gait_path, folder)
        b.progress_figure(sec, baseline_dir / f"{m}_progress.json" if baseline_dir is not None else None, folder)
        if track_steps is not None:
            record, reason = b.run_track(sec, gait_path, track_steps, folder)
        elif not runs:
            record, reason = None, "no run folder searched (give --runs DIR or --track-steps N)"
        elif not any(r.exists() for r in runs):
            record, reason = None, (f"no folder or file {', '.join(map(str, runs))} to search for run records "
                                    "(give --runs FILE|DIR ... or --track-steps N)")
        else:
            record = find_track_record(runs, m)
            where = ", ".join(map(str, runs))
            reason = (f"no biped-track/1 record of {m} in {where} (write one with: biped track --mechanism {m} "
                      f"--out runs/{m}_track.json; or give --track-steps N)")
        b.tracking(sec, record, reason, folder)
        sections.append(sec)
    if bench is not None:
        sec = Section("robustness")
        b.robustness(sec, Path(bench))
        sections.append(sec)
    report = Report(out, rows, sections, {"gaits": str(gaits), "baseline": str(baseline_dir),
                                          "runs": "(ran biped track here)" if track_steps else
                                          (", ".join(map(str, runs)) if runs else "None"),
                                          "bench": str(bench)},
                    machine=_machine())
    index = out / "index.html"
    write_text_atomic(index, render(report))
    progress(f"[index] {index} ({sum(len(s.artefacts) for s in sections)} artefacts, "
             f"{len(report.missing)} not available)")
    return report
