"""The gait optimization pipeline of ``biped optimize``, as one function: :func:`optimize_to_gait`.

warm start (a gait file's states and torques, its clock rescaled to the speed) -> the staged solve
(:func:`biped.control.optimize.solve.optimize_gait`, one NLP or one per link-mass scale,
:mod:`biped.control.optimize.multi_plant`) -> :func:`~biped.control.optimize.solve.refine_until`
(more RK4 substeps until the exported gait's periodicity error is below ``error_tol``) -> the
export (the nominal gait, the other members, the provenance) -> its checks (the 20 ms
re-simulation error, the path constraints on the samples), recorded in the gait's ``extra``.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

from biped.control.optimize.solve import OptimizationFailed


class RefinementFailed(OptimizationFailed):
    """The integrator refinement after the staged solve did not converge (``what``: for the
    command line's one-line message, "biped: refinement failed: ...")."""

    what = "refinement"


if TYPE_CHECKING:
    import numpy as np

    from biped.control.optimize.nlp import GaitNLP


def exported(nlp, z: np.ndarray) -> tuple[GaitNLP, np.ndarray]:
    """(the GaitNLP, its z) a gait file is written from: a MultiPlantNLP's nominal member."""
    if hasattr(nlp, "member_z"):
        return nlp.nominal, nlp.member_z(z)
    return nlp, z


def optimize_to_gait(bm, opts, stages, *, warm_start: str | Path | None = None,
                     mass_scales: Sequence[float] | None = None, mass_shared: str = "motors",
                     hold_nominal: bool = False, tracking_gains: dict | None = None, error_tol: float = 1e-7,
                     checkpoint_dir: str | Path | None = ".checkpoints",
                     progress: Callable[[str], None] | None = print):
    """Optimize a periodic minimum-COT gait of ``bm`` and return it as a :class:`~biped.control.formats.gait.Gait`.

    ``opts`` is the :class:`~biped.control.optimize.nlp.TranscriptionOptions`, ``stages`` the solve
    stages (:func:`~biped.control.optimize.solve.select_stages`). ``warm_start``: a gait file to
    start from; ``mass_scales``: one gait for these link-mass scales too (the x1 member is the gait
    returned, the others in ``extra["members"]``), sharing ``mass_shared``; ``hold_nominal``: hold
    the x1 member at the warm start's durations and torques; ``tracking_gains``: written to the
    file's ``tracking_gains``. Stage iterates are checkpointed in ``checkpoint_dir`` (a rerun
    resumes). Progress lines, and the summary at the end, go to ``progress``.

    Raises :class:`OptimizationFailed` (the staged solve), :class:`RefinementFailed`, ValueError
    (inconsistent options, a warm start of another mechanism).
    """
    from biped.control.formats.gait_check import lock_violations, path_violations, resimulation_error
    from biped.control.formats.provenance import software_versions
    from biped.control.optimize.export import export_gait
    from biped.control.optimize.solve import optimize_gait, refine_until
    from biped.robots.paths import urdf_record

    say = progress or (lambda s: None)
    names = [st.name for st in stages]
    make_nlp = None
    if mass_scales:
        from biped.control.optimize.multi_plant import multi_plant_factory

        scales = mass_scales
        make_nlp = multi_plant_factory(bm, scales, shared=mass_shared)
        say(f"{bm.name}: one gait for the link-mass scales {', '.join(f'x{s:g}' for s in scales)} "
            "(shared phase times and actuated joints; the x1 member is the gait written)")
    z0 = None
    if hold_nominal and not (mass_scales and warm_start):
        raise ValueError("--hold-nominal needs --mass-scales and --warm-start (the gait it holds)")
    if warm_start:
        from biped.control.formats.gait import file_stiffness, read_gait
        from biped.control.optimize.initial_guess import guess_from_gait
        from biped.control.optimize.nlp import GaitNLP

        start = read_gait(warm_start)
        first = GaitNLP(bm, dataclasses.replace(opts, cot_weight=stages[0].cot_weight,
                                                torque_weight=stages[0].torque_weight, substeps=stages[0].substeps))
        z0 = first.with_slacks(guess_from_gait(first, start, time_scale=start.velocity / opts.speed))
        if make_nlp is not None:  # every member starts from the file
            if hold_nominal:  # the file's durations and torques are the nominal's in every stage
                make_nlp = multi_plant_factory(bm, scales, shared=mass_shared,
                                               hold=[(T, U) for T, _, U in first.unpack(z0)])
                say("  the x1 member is held at the file's phase durations and torques: only the other "
                    "members are solved")
            z0 = make_nlp(first.opts).with_slacks(z0, first)
        say(f"{bm.name}: warm start from {warm_start} ({start.velocity:.3f} m/s, COT {start.cot:.4f})")
        k_file = file_stiffness(start) if start.mechanism == bm.name else None
        if first.k_idx is not None:
            say(f"  the stiffness starts at {first.stiffness(z0):.1f} N/m, free in "
                f"{opts.stiffness_bounds[0]:g}:{opts.stiffness_bounds[1]:g} N/m")
        elif k_file is not None and k_file != first.model_stiffness:
            say(f"  note: the file's springs are {k_file:g} N/m, the model's {first.model_stiffness:g} N/m: "
                "its states are only a guess, the gait is optimized for the model's")
    t0 = time.perf_counter()
    nlp, z, results = optimize_gait(bm, opts, stages=stages, z0=z0,
                                    checkpoint_dir=checkpoint_dir, progress=progress, make_nlp=make_nlp)
    urdf = urdf_record(bm.name)
    try:
        nlp, z, _, more = refine_until(bm, nlp, z, lambda n, zz: export_gait(*exported(n, zz), urdf)[0].error,
                                       tol=error_tol, checkpoint_dir=checkpoint_dir, progress=progress,
                                       make_nlp=make_nlp)
    except OptimizationFailed as exc:
        raise RefinementFailed(str(exc), exc.result) from exc
    results += more
    names += [r for r in (f"refine{2 ** k * stages[-1].substeps}" for k in range(1, len(more) + 1))]
    wall = time.perf_counter() - t0
    members = {}
    if make_nlp is not None:  # the other members: their COTs on the nodes, reported
        cots = nlp.member_cots(z)
        members = {"mass_scales": list(nlp.scales), "member_cots": {f"{s:g}": c for s, c in cots.items()}}
        say(f"{bm.name}: COT on the nodes per mass scale: " + ", ".join(f"x{s:g} {c:.4f}" for s, c in cots.items()))
        from biped.control.optimize.export import export_members

        members["members"], member_defect = export_members(nlp, z, urdf)
        members["member_integration_defect"] = member_defect
    gait, defect = export_gait(*exported(nlp, z), urdf, extra={**members,
        "solver": "ipopt (cyipopt), staged", "software": software_versions(), "stages": names,
        "iterations": sum(r.iterations for r in results),
        "wall_time": wall, "segments": nlp.opts.segments, "substeps": nlp.opts.substeps,
        "stage_settings": [{"name": st.name, "substeps": st.substeps, "accept": list(st.accept) if st.accept else None}
                           for st in stages],
        "options": {k: v for k, v in dataclasses.asdict(nlp.opts).items() if k not in ("cot_weight", "torque_weight")},
    })
    if tracking_gains:
        from biped.control.formats.gait import RELATIVE_CONE_MARGINS

        gait.extra["tracking_gains"] = tracking_gains
        gait.extra["cone_margins"] = RELATIVE_CONE_MARGINS  # its friction margins are fractions of mu
    resim = resimulation_error(bm, gait)
    viol = path_violations(bm, gait)
    gait.extra["resimulation_error"] = {"position": resim.position, "velocity": resim.velocity}
    gait.extra["path_violations"] = viol
    durations = ", ".join(f"{p.name} {p.t[-1] - p.t[0]:.4f} s" for p in gait.phases)
    say(f"{bm.name}: COT {gait.cot:.4f} (exact, from the samples), error {gait.error:.2e}, "
        f"speed {gait.velocity:.4f} m/s, stride {gait.stride:.4f} m, period {gait.period:.4f} s ({durations})")
    if nlp.k_idx is not None:
        say(f"  optimal spring stiffness {nlp.stiffness(z):.2f} N/m (bounds {opts.stiffness_bounds[0]:g}:"
            f"{opts.stiffness_bounds[1]:g} N/m; the model's {nlp.model_stiffness:g} N/m), in springs[*].stiffness")
    say(f"  wall time {wall:.1f} s; shooting defect vs accurate integration {defect:.1e}; "
        f"20 ms re-simulation error {resim.position:.1e} m/rad, {resim.velocity:.1e} m/s, rad/s")
    say("  path constraints on the samples: " + ", ".join(f"{k} {v:.1e}" for k, v in viol.items()))
    locks = lock_violations(bm, gait, tol=1e-3)  # N m / N: beyond what the node rows leave between nodes
    say("  locks on the samples: " + ("within their declaration" if not locks else
                                      "; ".join(v.message() for v in locks)))
    return gait
