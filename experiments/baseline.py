"""The paper's method run as ``biped baseline`` does: :func:`baseline_experiment`.

The successive optimizations (:func:`biped.control.optimize.baseline.run_baseline`, checkpointed),
their best point re-simulated at full accuracy as a gait file, the progression document
(``<mechanism>_progress.json``) and the paper's Fig. 9 (``<mechanism>_fig9.png``).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable


@dataclass
class BaselineOutcome:
    result: object  # biped.control.optimize.baseline.BaselineResult
    final: dict | None  # the re-simulated best point (None: no completed step)
    document: dict  # the progression document written
    progress_file: Path


def baseline_experiment(bm, opts, out: str | Path, checkpoint_dir: str | Path, seed: str | Path = "demo",
                        progress: Callable[[str], None] | None = None) -> BaselineOutcome:
    """Run the baseline on ``bm`` with ``opts`` (a BaselineOptions) from ``seed`` ("demo": the
    demonstration step, else a gait file) and write its files into ``out``; the completed runs
    are checkpointed in ``checkpoint_dir/<mechanism>[-seeded]`` (a rerun resumes)."""
    from biped.control.formats.gait import read_gait, write_gait
    from biped.control.formats.jsonio import strict, write_text_atomic
    from biped.control.optimize.baseline import accurate_gait, gait_guess, layout_for, progress_document, run_baseline

    guess = None
    if str(seed) != "demo":
        guess = gait_guess(bm, layout_for(bm, opts.knots), read_gait(seed), opts)
    ck = Path(checkpoint_dir) / (bm.name if str(seed) == "demo" else f"{bm.name}-seeded")
    t0 = time.perf_counter()
    result = run_baseline(bm, opts, checkpoint_dir=ck, progress=progress, guess=guess)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    gait, ev = accurate_gait(bm, result, opts)
    final = None
    if gait is not None:
        path = write_gait(gait, out / f"{bm.name}_baseline.json")
        final = {"gait_file": str(path), "cot": gait.cot, "error": gait.error, "speed": gait.velocity,
                 "stride": gait.stride, "period": gait.period, "energy": gait.energy,
                 "durations": {p.name: float(p.t[-1] - p.t[0]) for p in gait.phases},
                 "objective": ev.objective}
    doc = progress_document(bm, result, opts, final)
    doc["seed"] = str(seed)
    doc["command_wall_time"] = time.perf_counter() - t0
    progress_file = out / f"{bm.name}_progress.json"
    write_text_atomic(progress_file, json.dumps(strict(doc), indent=1, allow_nan=False))
    return BaselineOutcome(result, final, doc, progress_file)
