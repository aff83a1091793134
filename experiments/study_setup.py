"""A design study set up and run as ``biped study`` does: :func:`design_study`.

The grid (:func:`biped.experiments.study.make_grid`), the solve stages (checked), the seed gait
(default the mechanism's committed gait, checked once against the NLP) and the transcription
options it records (inherited; ``nlp_options`` override them), the study on Dask
(:func:`biped.experiments.study.run_on_dask`, resumable); its plots are the viz package's.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

# set by the study and its stages (a study's stiffness is its grid axis: a seed that co-optimized
# its stiffness, ``stiffness_bounds``, does not make every point co-optimize it)
_PER_POINT = ("speed", "segments", "substeps", "cot_weight", "torque_weight", "stiffness_bounds")


def seed_options(seed: dict | None) -> dict:
    """The transcription options a seed gait file records (``options``), less the per-point ones:
    by default a study solves the seed's own NLP, so its first wave continues the seed."""
    from biped.control.optimize.nlp import TranscriptionOptions
    from biped.control.optimize.options import upgrade_option_names

    known = {f.name for f in dataclasses.fields(TranscriptionOptions)}
    # an older file records renamed options by their old names (impulse_margin: impulse_floor)
    rec = upgrade_option_names((seed or {}).get("options") or {})
    return {k: v for k, v in rec.items() if k in known and k not in _PER_POINT}


def warm_stages(seed: dict) -> dict:
    """The solve of a study point started from a converged gait when the study names no stages: the
    minimum-COT stage alone, at the seed's own RK4 substeps (the ``substeps`` its file records).
    At the seed's own speed and stiffness that is the seed's own NLP, so the point returns the
    seed's optimum in a few iterations (springy_shin: 10); a neighbouring point continues from
    there. The default stages (a torque-regularized feasible stage first) would leave the seed's
    basin: springy_shin's own point ended at COT 0.0092 against its seed's 0.0072 in 458 s."""
    n = seed.get("substeps")
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise ValueError(f"seed gait: 'substeps' must be a positive integer (the RK4 substeps it was solved "
                         f"with), got {n!r}")
    return {"stages": ["min_cot"], "stage_substeps": {"min_cot": n}}


def nlp_options(items: list[str], base: dict | None = None) -> dict:
    """``NAME=VALUE`` pairs -> TranscriptionOptions fields (numbers), checked against its fields,
    over ``base``."""
    from biped.control.optimize.nlp import TranscriptionOptions

    known = {f.name: f for f in dataclasses.fields(TranscriptionOptions)}
    out = dict(base or {})
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name not in known or name in _PER_POINT:
            allowed = sorted(set(known) - set(_PER_POINT))
            raise ValueError(f"--nlp-option: expected NAME=VALUE with NAME one of {', '.join(allowed)}, got {item!r}")
        default = getattr(TranscriptionOptions, name)
        try:
            out[name] = (value.lower() in ("1", "true", "yes")) if isinstance(default, bool) else type(default)(value)
        except ValueError:
            raise ValueError(f"--nlp-option {name}: expected a {type(default).__name__}, got {value!r}") from None
    return out


def check_seed(bm, gait, path) -> None:
    """The seed gait must map onto this mechanism's NLP (checked once here, on a 1-segment NLP,
    rather than failing every first-wave point)."""
    from biped.control.optimize.initial_guess import guess_from_gait
    from biped.control.optimize.nlp import GaitNLP, TranscriptionOptions

    try:
        guess_from_gait(GaitNLP(bm, TranscriptionOptions(segments=1, substeps=1, cot_weight=0.0)), gait)
    except ValueError as exc:
        raise ValueError(f"--gait {path}: not a start for {bm.name}: {exc}") from None


@dataclass
class StudyOutcome:
    rows: dict  # point id -> its row (status, cot, ...)

    @property
    def converged(self) -> int:
        return sum(r["status"] == "converged" for r in self.rows.values())

    @property
    def best(self) -> dict | None:
        """The converged point of the lowest COT."""
        return min((r for r in self.rows.values() if r["status"] == "converged"), key=lambda r: r["cot"],
                   default=None)


def design_study(mechanism: str, out: str | Path, *, params: str | Path | None = None, stiffness: str | None = None,
                 speed: str = "0.6", segments: int = 10, stages: list[str] | None = None, substeps: int | None = None,
                 stage_substeps: dict | None = None, accept: dict | None = None, seed_gait: str | Path | None = None,
                 nlp_option: list[str] | None = None, scheduler: str | None = None, workers: int | None = None,
                 retry_failed: bool = False,
                 progress: Callable[[str], None] | None = print) -> StudyOutcome:
    """One gait optimization per (stiffness, speed) grid point (ranges ``start:stop:count`` or one
    value) of ``mechanism``, into ``out`` (a rerun resumes it). ``seed_gait``: the gait the first
    wave starts from (default the committed gait, when there is one; "cold": none)."""
    from biped.control.formats.gait import read_gait
    from biped.control.optimize.solve import DEFAULT_STAGES, select_stages
    from biped.dynamics.model import load_model
    from biped.experiments.study import StudySpec, make_grid, run_on_dask
    from biped.robots.params import load_params
    from biped.robots.paths import gait_label, gaits_dir

    params = load_params(params)
    bm = load_model(mechanism, params)
    grid = make_grid(mechanism, bool(bm.springs), stiffness, speed, params.springy_shin.stiffness)
    if segments < 1:
        raise ValueError(f"--segments: must be at least 1, got {segments}")
    given_stages = bool(stages)
    stages = list(stages) if stages else [st.name for st in DEFAULT_STAGES]
    select_stages(stages, substeps=substeps, stage_substeps=stage_substeps, accept=accept)  # checks them
    seed_path = seed_gait if seed_gait is not None else gaits_dir() / f"{mechanism}.json"
    seed, source = None, "cold"
    if seed_path != "cold" and (seed_gait is not None or Path(seed_path).is_file()):
        check_seed(bm, read_gait(seed_path), seed_path)
        seed, source = json.loads(Path(seed_path).read_text()), gait_label(seed_path)
    inherited = seed_options(seed)
    nlp = nlp_options(nlp_option or [], inherited)
    if inherited and progress:
        from biped.control.optimize.nlp import TranscriptionOptions

        own = {k: v for k, v in inherited.items() if v != getattr(TranscriptionOptions, k)}
        progress("transcription options of the seed gait: " + (", ".join(f"{k}={v}" for k, v in own.items())
                 or "the defaults") + " (--nlp-option NAME=VALUE overrides)")
    options = {"segments": segments, "stages": stages, "transcription": nlp}
    if seed is not None and not (given_stages or substeps is not None or stage_substeps or accept):
        options["warm_stages"] = warm_stages(seed)
        if progress:
            progress(f"points started from a converged gait solve {options['warm_stages']['stages'][0]} at "
                     f"{seed.get('substeps')} RK4 substeps, the seed's own (cold points: {','.join(stages)}; "
                     "--stages overrides both)")
    if substeps is not None:
        options["substeps"] = substeps
    if stage_substeps:
        options["stage_substeps"] = stage_substeps
    if accept:
        options["accept"] = {k: list(v) for k, v in accept.items()}
    spec = StudySpec(mechanism, params, grid, seed_gait=seed, seed_source=source, options=options)
    rows = run_on_dask(spec, out, scheduler=scheduler, workers=workers, retry_failed=retry_failed)
    return StudyOutcome(rows)
