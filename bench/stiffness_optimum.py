"""The best spring stiffness of each springy mechanism: the stiffness co-optimized with the gait.

For each springy mechanism M this runs three ``biped optimize`` commands, one after the other:

1. ``coopt``: from the committed gait (k = 2000 N/m, the robot's own; ``--start-dir`` for other
   start gaits), the staged solve with the spring stiffness k (shared by both legs) one more NLP
   variable within the bounds::

       biped optimize --mechanism M --warm-start gaits/M.json --optimize-stiffness 500:8000 \\
           --out OUT/M.json --checkpoint-dir OUT/.checkpoints

2. ``refine16``: that gait projected onto a 16-substep RK4 transcription (k still free, anchored),
   so that the path constraints also hold on the accurate 1 kHz samples, not only at the RK4
   points (springy_shin's 8-substep gait leaks between them)::

       biped optimize --mechanism M --warm-start OUT/M.json --optimize-stiffness 500:8000 \\
           --stages refine --substeps 16 --out OUT/refine16/M.json --checkpoint-dir OUT/refine16/.checkpoints

3. ``same_gait``: to tell the stiffness's share of the gain from the new gait's, the co-optimized
   gait re-optimized at the model's own stiffness, starting at it (no feasibility stage)::

       biped optimize --mechanism M --warm-start OUT/M.json --stages min_cot,refine \\
           --out OUT/fixed2000_direct/M.json --checkpoint-dir OUT/fixed2000_direct/.checkpoints

It writes ``OUT/stiffness_optimum.{csv,md,json}``: per mechanism and run the stiffness (N/m), the
exact COT of the exported gait's samples, its periodicity error, 20 ms re-simulation error, the
largest path-constraint violation on its samples, wall time and IPOPT iterations, beside the
start gait's. Each run's output is kept in its ``.log`` beside its gait file. A run that
fails is kept in the table with its status and the last stage line of its log (how far it got),
never dropped. A gait file that already exists in OUT is not recomputed; an interrupted run
resumes from its checkpoints.

Run (from the repository root):  python bench/stiffness_optimum.py [--out DIR] [--bounds 500:8000]
[--start-dir DIR]. The optimum is local and depends on the start: from the springy_shin gait of
commit b2da531 (``mkdir -p /tmp/b2 && git show b2da531:gaits/springy_shin.json >
/tmp/b2/springy_shin.json``, then ``--start-dir /tmp/b2 --mechanisms springy_shin``) it is another
one than from the current committed gait (the README at 5a8fcbd, "Co-optimizing the spring stiffness").
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import time
from pathlib import Path

from biped.control.formats.jsonio import atomic_text, dumps, write_text_atomic  # noqa: E402

SPRINGY = ("springy_shin", "semi_telescopic")
FIELDS = ("mechanism", "run", "status", "stiffness", "cot", "error", "resim_position", "resim_velocity",
          "worst_path", "stride", "period", "wall_time", "iterations", "command", "note")


def commands(mechanism: str, out: Path, bounds: str, start: Path) -> list[tuple[str, Path, list[str]]]:
    """(run name, gait file, ``biped optimize`` arguments) of the three runs, in order; the first
    starts from ``start`` (a gait file of the mechanism)."""
    coopt = out / f"{mechanism}.json"

    def sub(name: str) -> tuple[Path, list[str]]:
        gait = out / name / f"{mechanism}.json"
        return gait, ["--out", str(gait), "--checkpoint-dir", str(out / name / ".checkpoints")]

    r16, r16_io = sub("refine16")
    same, same_io = sub("fixed2000_direct")
    base = ["optimize", "--mechanism", mechanism]
    return [
        ("coopt", coopt, base + ["--warm-start", str(start), "--optimize-stiffness", bounds,
                                 "--out", str(coopt), "--checkpoint-dir", str(out / ".checkpoints")]),
        ("refine16", r16, base + ["--warm-start", str(coopt), "--optimize-stiffness", bounds, "--stages", "refine",
                                  "--substeps", "16"] + r16_io),
        ("same_gait", same, base + ["--warm-start", str(coopt), "--stages", "min_cot,refine"] + same_io),
    ]


def last_stage_line(log: str) -> str:
    """The last line of a run's log that is not an iteration line: how far a failed run got."""
    lines = [ln.strip() for ln in log.splitlines() if ln.strip() and not ln.lstrip().startswith("iter ")]
    return lines[-1] if lines else ""


def unconverged_stages(log: str) -> str:
    """The log's lines of intermediate stages that stopped unconverged (the run went on from their
    iterate, so it exits 0): the figures of such a run are a projection of an unfinished search."""
    return "; ".join(ln.strip() for ln in log.splitlines() if "stopped unconverged" in ln)


def solve(args: list[str], gait: Path) -> tuple[int, str]:
    """Run one optimization unless its gait file exists; (exit code, a note: the last stage line of
    a failed run's log, or the stages that stopped unconverged)."""
    log = gait.with_suffix(".log")
    if not gait.is_file():
        gait.parent.mkdir(parents=True, exist_ok=True)
        print("biped " + " ".join(args), flush=True)
        t0 = time.perf_counter()
        with open(log, "w") as fh:  # streamed: the log shows the iterations as they come
            proc = subprocess.run([sys.executable, "-m", "biped.cli.main", *args], stdout=fh,
                                  stderr=subprocess.STDOUT, check=False)
        print(f"  exit {proc.returncode} after {time.perf_counter() - t0:.1f} s (log {log})", flush=True)
        if proc.returncode:
            return proc.returncode, last_stage_line(log.read_text())
    return 0, unconverged_stages(log.read_text()) if log.is_file() else ""


def figures(path: Path) -> dict:
    """k (N/m), COT, error, re-simulation error (m, m/s), worst path violation, stride (m), period
    (s), wall time (s) and iterations recorded in a gait file."""
    from biped.control.formats.gait import file_stiffness, read_gait

    g = read_gait(path)
    resim = g.extra.get("resimulation_error") or {}
    path_v = g.extra.get("path_violations") or {}
    return {"stiffness": file_stiffness(g), "cot": g.cot, "error": g.error, "resim_position": resim.get("position"),
            "resim_velocity": resim.get("velocity"), "worst_path": max(path_v.values(), default=None),
            "stride": g.stride, "period": g.period, "wall_time": g.extra.get("wall_time"),
            "iterations": g.extra.get("iterations")}


def run(mechanism: str, out: Path, bounds: str, start_dir: Path) -> list[dict]:
    start = start_dir / f"{mechanism}.json"
    rows = [{"mechanism": mechanism, "run": "start", "status": "converged", "command": str(start), **figures(start)}]
    for name, gait, args in commands(mechanism, out, bounds, start):
        rc, note = solve(args, gait)
        row = {"mechanism": mechanism, "run": name, "command": "biped " + " ".join(args)}
        if rc != 0:
            rows.append({**row, "status": f"failed (exit {rc})", "note": note})
            if name == "coopt":  # the others start from its gait
                break
            continue
        status = "converged" if not note else "converged after an unconverged stage (see note)"
        rows.append({**row, "status": status, "note": note, **figures(gait)})
    return rows


def write_tables(rows: list[dict], out: Path) -> None:
    with atomic_text(out / "stiffness_optimum.csv") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in FIELDS})
    write_text_atomic(out / "stiffness_optimum.json", dumps(rows, indent=1))

    def num(x, fmt):
        return "-" if x is None else format(x, fmt)

    lines = ["| mechanism | run | status | k N/m | exact COT | error | re-sim m, m/s | worst path | wall s | iterations |",
             "|" + "---|" * 10]
    notes = []
    for r in rows:
        resim = f"{num(r.get('resim_position'), '.1e')}, {num(r.get('resim_velocity'), '.1e')}"
        lines.append(f"| {r['mechanism']} | {r['run']} | {r['status']} | {num(r.get('stiffness'), '.1f')} | "
                     f"{num(r.get('cot'), '.4f')} | {num(r.get('error'), '.1e')} | {resim} | "
                     f"{num(r.get('worst_path'), '.1e')} | {num(r.get('wall_time'), '.0f')} | "
                     f"{num(r.get('iterations'), 'd')} |")
        if r.get("note"):
            notes.append(f"- {r['mechanism']} {r['run']}: {r['note']}")
    write_text_atomic(out / "stiffness_optimum.md", "\n".join(lines + [""] + notes) + "\n")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="bench/stiffness_optimum", help="output folder (default %(default)s)")
    ap.add_argument("--bounds", default="500:8000", help="stiffness bounds LO:HI, N/m (default %(default)s)")
    ap.add_argument("--mechanisms", default=",".join(SPRINGY), help="comma-separated (default %(default)s)")
    ap.add_argument("--start-dir", default=None,
                    help="folder of the start gaits <mechanism>.json (default: the committed gaits/)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from biped.robots.paths import gaits_dir

    start_dir = Path(args.start_dir) if args.start_dir else gaits_dir()
    rows = [r for m in args.mechanisms.split(",") for r in run(m, out, args.bounds, start_dir)]
    write_tables(rows, out)
    print((out / "stiffness_optimum.md").read_text())
    return 0 if all(r["status"] == "converged" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
