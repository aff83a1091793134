"""Speed on command: each mechanism walks 0.4 -> 0.8 -> 0.5 m/s through its gait library.

Each walk is ``biped track -m M --speed 0.4,0.8@5,0.5@10 --steps 40`` (about 15 s: the library's
gaits of gaits/library/<M>/ and the committed 0.6 m/s gait, switched one neighbour per touch-down,
:mod:`biped.control.track.speed_schedule`). Per mechanism it writes ``<M>.json`` (the run's summary,
its speed command's per-step record and the failure, without the per-tick data) and a table
``speed_command.md``: steps walked, gait switches, and per commanded speed the mean achieved speed
over the steps that tracked that speed's gait. A mechanism whose ``<M>.json`` exists is not walked
again (``--fresh`` walks it again).

Run:  python bench/speed_command.py [--mechanisms kneed,...] [--speed 0.4,0.8@5,0.5@10] [--steps 40] [--hold 1] [--rungs 2] [--fresh]
Writes bench/speed_command/<mechanism>.json and speed_command.md (or --out DIR).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import as_completed
from pathlib import Path

from biped.control.formats.gait import read_gait
from biped.control.formats.jsonio import write_text_atomic
from biped.control.track.loop import TrackOptions, run_tracking
from biped.control.track.speed_schedule import parse_speed_command
from biped.experiments.bench_runs import dask_executor
from biped.robots.paths import committed_gait

ROOT = Path(__file__).resolve().parent.parent
MECHANISMS = ("kneed", "springy_shin", "semi_telescopic", "semi_compass")


def speed_walk(mech: str, spec: str, steps: int, hold: int = 1, rungs: int = 2) -> dict:
    """One walk: the record without its ticks."""
    t = time.process_time()
    rec = run_tracking(read_gait(committed_gait(mech)),
                       TrackOptions(steps=steps, speed_command=parse_speed_command(spec), speed_hold=hold,
                                    speed_rungs=rungs))
    out = {k: rec[k] for k in ("schema", "mechanism", "options", "disturbances", "summary", "speed_command")}
    out["phase_switches"] = len(rec["phase_switches"])
    out["cpu_s"] = time.process_time() - t
    return out


def table(runs: dict[str, dict]) -> str:
    """Markdown: per mechanism the steps walked, the failure, the switches, and per commanded speed
    (in the command's order) the mean achieved speed over the steps that tracked its gait."""
    spec = next(iter(runs.values()))["speed_command"]["command"]
    speeds = list(dict.fromkeys(float(x.split("@")[0]) for x in spec.split(",")))
    head = "| mechanism | steps walked | failure | gait switches | " + " | ".join(
        f"achieved at {v:g} m/s" for v in speeds) + " |"
    lines = [head, "|---|---|---|---|" + "---|" * len(speeds)]
    for m in MECHANISMS:
        r = runs.get(m)
        if r is None:
            continue
        s, sc = r["summary"], r["speed_command"]
        cells = []
        for v in speeds:
            got = [st["achieved"] for st in sc["steps"]
                   if st["achieved"] is not None and abs(st["commanded"] - v) < 1e-9 and abs(st["gait_speed"] - v) < 1e-6]
            cells.append(f"{sum(got) / len(got):.3f} ({len(got)} steps)" if got else "")
        f = s["failure"]
        lines.append(f"| {m} | {s['steps_completed']}/{s['steps_asked']} | "
                     f"{f['name'] + ' at t = ' + format(f['t'], '.2f') + ' s' if f else ''} | {len(sc['switches'])} | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def library_table(mechs) -> str:
    """Markdown: the gait library (scripts/make_library.sh): per mechanism and speed, the COT, stride and step period."""
    from biped.control.track.speed_schedule import library_gaits

    lines = ["| mechanism | speed m/s | COT | stride m | period s | file |", "|---|---|---|---|---|---|"]
    for m in MECHANISMS:
        if m not in mechs:
            continue
        for g in library_gaits(m):
            name = f"gaits/{m}.json" if abs(g.velocity - 0.6) < 1e-6 else f"gaits/library/{m}/{m}_{g.velocity:.2f}.json"
            lines.append(f"| {m} | {g.velocity:.2f} | {g.cot:.4f} | {g.stride:.4f} | {g.period:.4f} | `{name}` |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mechanisms", default=",".join(MECHANISMS))
    ap.add_argument("--speed", default="0.4,0.8@5,0.5@10")
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--hold", type=int, default=1, help="steps each rung is walked at least (default 1)")
    ap.add_argument("--rungs", type=int, default=2, help="rungs from a library gait to the next (default 2)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default=str(ROOT / "bench" / "speed_command"))
    ap.add_argument("--fresh", action="store_true")
    a = ap.parse_args(argv)
    parse_speed_command(a.speed)  # a bad command fails here, not in a worker
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    mechs = a.mechanisms.split(",")
    runs = {m: json.loads((out / f"{m}.json").read_text()) for m in mechs
            if (out / f"{m}.json").is_file() and not a.fresh}
    todo = [m for m in mechs if m not in runs]
    with dask_executor(None, a.workers) as ex:
        futures = {ex.submit(speed_walk, m, a.speed, a.steps, a.hold, a.rungs): m for m in todo}
        for fut in as_completed(futures):
            m = futures[fut]
            runs[m] = fut.result()
            write_text_atomic(out / f"{m}.json", json.dumps(runs[m], indent=1) + "\n")
            s = runs[m]["summary"]
            print(f"{m}: {s['steps_completed']}/{s['steps_asked']} steps, fell {s['fell']}", flush=True)
    text = table(runs) + "\n" + library_table(list(runs))
    write_text_atomic(out / "speed_command.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
