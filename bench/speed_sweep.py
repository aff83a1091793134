"""COT against speed: one periodic gait optimization per speed, each warm-started from its neighbour.

For each speed of the sweep (m/s) this runs ``biped optimize --mechanism M --speed c
--warm-start PREVIOUS`` (the first from the committed ``gaits/M.json``, rescaled in time), writes
every gait to ``OUT/M_<c>.json`` and a table ``OUT/M_speed_sweep.csv`` (speed, COT, error,
stride, period, phase durations, wall time, status) and the curve ``OUT/M_speed_sweep.png``.
A speed whose optimization fails is kept in the table with its status, never dropped. A speed
already in OUT (its gait file exists) is not recomputed, so an interrupted sweep resumes.

Run:  python bench/speed_sweep.py --mechanism semi_compass --speeds 0.3:1.2:10 [--out DIR]
      python bench/speed_sweep.py --mechanism springy_shin --optimize-args "--substeps 6 --stages min_cot"

``--optimize-args`` are passed on to every ``biped optimize`` (e.g. the committed line's
integrator; from a converged neighbour the ``feasible`` stage's torque regularization pulls the
gait out of its basin, so a warm-started family skips it).
"""

from __future__ import annotations

import argparse
import csv
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from biped.control.formats.jsonio import atomic_text, save_figure  # noqa: E402
from biped.robots.paths import committed_gait


def speeds_from(spec: str) -> list[float]:
    try:
        a, b, n = spec.split(":")
        return [round(float(s), 6) for s in np.linspace(float(a), float(b), int(n))]
    except ValueError as exc:
        raise SystemExit(f"--speeds: expected start:stop:count, got {spec!r}") from exc


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mechanism", default="semi_compass")
    ap.add_argument("--speeds", default="0.3:1.2:10", help="start:stop:count, m/s")
    ap.add_argument("--out", default="bench/speed_sweep")
    ap.add_argument("--start", default=None, help="gait file to start from (default gaits/<mechanism>.json)")
    ap.add_argument("--optimize-args", default="", help="more options for each `biped optimize`, one string")
    args = ap.parse_args()
    from biped.control.formats.gait import read_gait

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = Path(args.start) if args.start else committed_gait(args.mechanism)
    speeds = speeds_from(args.speeds)
    # march outwards from the start gait's speed, so each point starts from a converged neighbour
    c0 = read_gait(start).velocity
    order = sorted(speeds, key=lambda c: (c < c0, abs(c - c0)))
    rows = {}
    prev_up, prev_down = start, start
    for c in order:
        gait_file = out / f"{args.mechanism}_{c:.3f}.json"
        warm = prev_up if c >= c0 else prev_down
        t0 = time.perf_counter()
        status = "cached"
        if not gait_file.exists():
            cmd = [sys.executable, "-m", "biped.cli.main", "optimize", "--mechanism", args.mechanism,
                   "--speed", str(c), "--warm-start", str(warm), "--out", str(gait_file),
                   "--checkpoint-dir", str(out / ".checkpoints" / f"{c:.3f}")] + shlex.split(args.optimize_args)
            print(f"speed {c:.3f} m/s: warm start from {warm}", flush=True)
            proc = subprocess.run(cmd, capture_output=True, text=True)
            status = "ok" if proc.returncode == 0 else f"failed (exit {proc.returncode})"
            if proc.returncode != 0:
                print(proc.stdout[-2000:], proc.stderr[-2000:], sep="\n")
        wall = time.perf_counter() - t0
        if gait_file.exists():
            g = read_gait(gait_file)
            rows[c] = {"speed": c, "cot": g.cot, "error": g.error, "stride": g.stride, "period": g.period,
                       "durations": " ".join(f"{p.name}={p.t[-1] - p.t[0]:.4f}" for p in g.phases),
                       "wall_s": round(wall, 1) if status != "cached" else g.extra.get("wall_time", ""),
                       "status": status}
            if c >= c0:
                prev_up = gait_file
            else:
                prev_down = gait_file
        else:
            rows[c] = {"speed": c, "cot": "", "error": "", "stride": "", "period": "", "durations": "",
                       "wall_s": round(wall, 1), "status": status}
        print(f"  {rows[c]}", flush=True)
    table = [rows[c] for c in sorted(rows)]
    csv_path = out / f"{args.mechanism}_speed_sweep.csv"
    with atomic_text(csv_path) as fh:
        w = csv.DictWriter(fh, fieldnames=list(table[0]))
        w.writeheader()
        w.writerows(table)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in table if r["cot"] != ""]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([r["speed"] for r in ok], [r["cot"] for r in ok], "o-", label="optimal gait")
    bad = [r["speed"] for r in table if r["cot"] == ""]
    if bad:
        ax.plot(bad, [0.0] * len(bad), "rx", label="not converged")
    ax.set_xlabel("average speed (m/s)")
    ax.set_ylabel("cost of transport (Eq. 12)")
    ax.set_title(f"{args.mechanism}: COT against speed")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, out / f"{args.mechanism}_speed_sweep.png", dpi=120)
    print(f"wrote {csv_path} and {out / f'{args.mechanism}_speed_sweep.png'}")
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
