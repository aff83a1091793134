"""Reproducible gaits: every ``biped optimize`` line of ``scripts/make_gaits.sh`` rerun and compared
with the committed file it names.

Each line runs with its output and checkpoints in a scratch folder (``--work``, default
``.regenerate/``, not committed) from the repository root, warm-started from the committed files
it names (so each row tests one line), and its gait is compared with the committed one
(:mod:`biped.experiments.regenerate`: COT to 1e-6 relative, samples to 1e-5). The lines run on
Dask, as ``biped study`` and the robustness benches (``--workers``, ``--scheduler``); each row is
written to regenerate.csv as it returns, so an interrupted run loses nothing and the same command
again runs only the rest, and the lines edited since (``--fresh`` starts over).

Run:  python bench/regenerate_gaits.py [--workers N] [--only PATH,...] [--fresh]
Writes bench/regenerate/regenerate.{csv,md} (or --out DIR).
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from concurrent.futures import as_completed
from pathlib import Path

from biped.control.formats.jsonio import write_text_atomic
from biped.experiments.bench_runs import ResultsFile, dask_executor
from biped.experiments.regenerate import COT_RTOL, SAMPLE_TOL, regenerate_line, script_lines
from biped.experiments.timing import reference_workload

ROOT = Path(__file__).resolve().parent.parent
FIELDS = ["out", "status", "cot_file", "cot_line", "cot_rel", "stride_file", "stride_line", "max_sample_diff",
          "iterations", "wall_s", "ref_us", "error", "line"]


def _g(x: object, digits: int = 4) -> str:
    if x in (None, ""):
        return ""
    try:
        return f"{float(x):.{digits}g}"  # type: ignore[arg-type]
    except ValueError:
        return str(x)


def _done(row: dict | None, args: list[str]) -> bool:
    """A row of this very line (a line edited since its row was written runs again)."""
    return row is not None and row.get("line") == "biped optimize " + shlex.join(args)


def table(rows: list[dict]) -> str:
    lines = [f"Reproduces: the COT within {COT_RTOL:g} relative and every sample within {SAMPLE_TOL:g}. "
             "Each wall time is beside the reference workload of the run that measured it (the VM's speed "
             "varies; compare ratios).", ""]
    lines += ["| committed file | status | COT file | COT line | stride file (m) | stride line (m) | "
              "max sample diff | iterations | wall (s) | reference workload (us) |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        status = r["status"] + (f" ({r['error']})" if r.get("error") else "")
        lines.append(f"| {r['out']} | {status} | {_g(r.get('cot_file'))} | {_g(r.get('cot_line'))} | "
                     f"{_g(r.get('stride_file'))} | {_g(r.get('stride_line'))} | {_g(r.get('max_sample_diff'), 2)} | "
                     f"{r.get('iterations') or ''} | {_g(r.get('wall_s'), 3)} | {_g(r.get('ref_us'), 3)} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=None, help="local Dask worker processes (default: all cores)")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS", help="an existing Dask cluster (tcp://host:port)")
    ap.add_argument("--script", default=str(ROOT / "scripts" / "make_gaits.sh"))
    ap.add_argument("--only", default="", metavar="PATH,...", help="only the lines writing these committed files")
    ap.add_argument("--work", default=str(ROOT / ".regenerate"), help="scratch folder of the regenerated files")
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds per line before it counts as failed")
    ap.add_argument("--out", default=str(ROOT / "bench" / "regenerate"))
    ap.add_argument("--fresh", action="store_true", help="run every line again")
    args = ap.parse_args(argv)
    try:
        lines = script_lines(args.script)
    except (OSError, ValueError) as exc:
        print(f"bench/regenerate_gaits.py: {exc}", file=sys.stderr)
        return 2
    only = [s.strip() for s in args.only.split(",") if s.strip()]
    outs = [a[a.index("--out") + 1] for a in lines]
    for o in only:
        if o not in outs:
            print(f"bench/regenerate_gaits.py: --only {o!r}: no line writes it; known: {', '.join(outs)}",
                  file=sys.stderr)
            return 2
    # a file written by two lines (the second starts from the first's output) is checked by its last line
    every = {a[a.index("--out") + 1]: a for a in lines}
    todo = {o: a for o, a in every.items() if not only or o in only}
    out = Path(args.out)
    ref = reference_workload()
    print(f"reference workload (crba + nle + jacobians + kinematics, kneed): {ref:.2f} us", flush=True)
    try:
        results = ResultsFile(out / "regenerate.csv", FIELDS, key=lambda r: r["out"], fresh=args.fresh,
                              order=lambda keys: list(every))
    except ValueError as exc:
        print(f"bench/regenerate_gaits.py: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        with dask_executor(args.scheduler, args.workers, progress=lambda s: print(s, flush=True)) as executor:
            futures = {executor.submit(regenerate_line, a, ROOT, args.work, args.timeout): o
                       for o, a in todo.items() if not _done(results.get(o), a)}
            for k, f in enumerate(as_completed(futures), 1):
                row = f.result() | {"ref_us": ref}
                results.add(row)
                print(f"[{k}/{len(futures)}, {time.perf_counter() - t0:.0f} s] {row['out']}: {row['status']} "
                      f"(COT {_g(row.get('cot_line'))} vs {_g(row.get('cot_file'))}, {_g(row.get('wall_s'), 3)} s)",
                      flush=True)
    except KeyboardInterrupt:
        print(f"interrupted; the finished lines are in {out / 'regenerate.csv'}: the same command runs the rest",
              file=sys.stderr)
        return 130
    except ValueError as exc:
        print(f"bench/regenerate_gaits.py: {exc}", file=sys.stderr)
        return 2
    # the table: every line's row this file holds, of this script's lines as they are now
    shown = [r for o, a in every.items() if _done(r := results.get(o), a)]
    rows = [results.get(o) for o in todo]
    text = table([r for r in shown if r is not None])
    write_text_atomic(out / "regenerate.md", text)
    print(text)
    return 0 if all(r and r["status"] == "reproduces" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
