"""The best spring stiffness of each springy mechanism: the stiffness co-optimized with the gait.

For each springy mechanism this runs, from the committed gait (k = 2000 N/m, the robot's own)::

    biped optimize --mechanism M --warm-start gaits/M.json --optimize-stiffness 500:8000 \
        --out OUT/M.json --checkpoint-dir OUT/.checkpoints

(the spring stiffness k, shared by both legs, one more NLP variable within the bounds), and writes
``OUT/stiffness_optimum.{csv,md,json}``: per mechanism the optimal k (N/m), the exact COT of the
exported gait's samples, its periodicity error, 20 ms re-simulation error, wall time and IPOPT
iterations, beside the same figures of the committed fixed-k gait. Each run's output is kept in
``OUT/M.log``. A run that fails is kept in the table with its status and the last stage line of
its log (how far it got), never dropped. A mechanism whose gait file already exists in OUT is not
recomputed; an interrupted run resumes from its checkpoints.

Run (from the repository root):  python bench/stiffness_optimum.py [--out DIR] [--bounds 500:8000]
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import time
from pathlib import Path

SPRINGY = ("springy_shin", "semi_telescopic")
FIELDS = ("mechanism", "status", "stiffness", "cot", "error", "resim_position", "resim_velocity", "stride",
          "period", "wall_time", "iterations", "default_stiffness", "default_cot", "default_error",
          "default_wall_time", "default_iterations", "note")


def command(mechanism: str, out: Path, bounds: str) -> list[str]:
    """The ``biped optimize`` command line of one co-optimization."""
    return [sys.executable, "-m", "biped.control.cli", "optimize", "--mechanism", mechanism,
            "--warm-start", f"gaits/{mechanism}.json", "--optimize-stiffness", bounds,
            "--out", str(out / f"{mechanism}.json"), "--checkpoint-dir", str(out / ".checkpoints")]


def figures(path: Path, prefix: str = "") -> dict:
    """k (N/m), COT, error, re-simulation error, stride (m), period (s), wall time (s), iterations of a gait file."""
    from biped.control.gaitfile import file_stiffness, read_gait

    g = read_gait(path)
    resim = g.extra.get("resimulation_error") or {}
    row = {"stiffness": file_stiffness(g), "cot": g.cot, "error": g.error, "wall_time": g.extra.get("wall_time"),
           "iterations": g.extra.get("iterations")}
    if not prefix:
        row.update(resim_position=resim.get("position"), resim_velocity=resim.get("velocity"), stride=g.stride,
                   period=g.period)
    return {prefix + k: v for k, v in row.items()}


def last_stage_line(log: str) -> str:
    """The last line of a run's log that is not an iteration line: how far a failed run got."""
    lines = [ln.strip() for ln in log.splitlines() if ln.strip() and not ln.lstrip().startswith("iter ")]
    return lines[-1] if lines else ""


def run(mechanism: str, out: Path, bounds: str) -> dict:
    gait = out / f"{mechanism}.json"
    row: dict = {"mechanism": mechanism, **figures(Path(f"gaits/{mechanism}.json"), "default_")}
    if not gait.is_file():
        cmd = command(mechanism, out, bounds)
        print(" ".join(cmd[2:]), flush=True)
        t0 = time.perf_counter()
        log = out / f"{mechanism}.log"
        with open(log, "w") as fh:  # streamed: the log shows the iterations as they come
            proc = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, check=False)
        print(f"  exit {proc.returncode} after {time.perf_counter() - t0:.1f} s (log {log})", flush=True)
        if proc.returncode != 0:
            row.update(status=f"failed (exit {proc.returncode})", note=last_stage_line(log.read_text()))
            return row
    row.update(status="converged", **figures(gait))
    return row


def write_tables(rows: list[dict], out: Path) -> None:
    with open(out / "stiffness_optimum.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in FIELDS})
    (out / "stiffness_optimum.json").write_text(json.dumps(rows, indent=1))

    def num(x, fmt):
        return "-" if x is None else format(x, fmt)

    head = "| mechanism | k N/m | exact COT | error | wall s | iterations | at 2000 N/m: COT | error | wall s | iterations |"
    lines = [head, "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['mechanism']} ({r['status']}) | {num(r.get('stiffness'), '.1f')} | "
                     f"{num(r.get('cot'), '.4f')} | {num(r.get('error'), '.1e')} | {num(r.get('wall_time'), '.0f')} | "
                     f"{num(r.get('iterations'), 'd')} | {num(r['default_cot'], '.4f')} | "
                     f"{num(r['default_error'], '.1e')} | {num(r['default_wall_time'], '.0f')} | "
                     f"{num(r['default_iterations'], 'd')} |")
    (out / "stiffness_optimum.md").write_text("\n".join(lines) + "\n")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="bench/stiffness_optimum", help="output folder (default %(default)s)")
    ap.add_argument("--bounds", default="500:8000", help="stiffness bounds LO:HI, N/m (default %(default)s)")
    ap.add_argument("--mechanisms", default=",".join(SPRINGY), help="comma-separated (default %(default)s)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = [run(m, out, args.bounds) for m in args.mechanisms.split(",")]
    write_tables(rows, out)
    print((out / "stiffness_optimum.md").read_text())
    return 0 if all(r["status"] == "converged" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
