"""One gait for several plants: the gait NLP of each link-mass scale side by side, coupled.

A controller tracks one reference: the actuated joints' trajectory and the phase times of a gait
file. On a robot whose links weigh 10 % more or less than the model's, the passive degrees of
freedom (the base, the springy shins) then move by that robot's own dynamics: a lighter robot
rides higher on its stance spring, its rear toe unloads differently. A gait optimized for the
nominal model alone may keep its margins (a spring off its stop, a toe inside its cone) only
for the nominal mass.

:class:`MultiPlantNLP` asks for margins that hold on every plant of a set of mass scales (e.g.
0.9, 1, 1.1). It holds one :class:`~biped.control.optimize.nlp.GaitNLP` per scale (the
mechanism built with every link's mass and inertia times the scale, as
:func:`biped.dynamics.plant.plant_model` builds the tracking experiments' plants), each with
its own states, torques and constraints: its own dynamics, events, impacts, friction cones,
spring strokes, clearances and periodicity. Coupling rows (linear equalities) make the members
share what the controller tracks:

- every phase's duration;
- the actuated joints' positions (rad) at a single-support phase's interior nodes (``shared``:
  ``"motors"``, the default), leaving out joints the phase locks (already equal in every member,
  by their own rows); ``"swing"``: only the swing leg's joints; ``"all"``: in double support too.
  Double support is left out by default because there the two hips fix the whole closed chain
  (semi_telescopic: both knees locked, 2 DOF), so every member would have the same spring
  compressions and axial toe forces, and only the toes' transverse forces to carry a weight 10 %
  more or less: the rear toe's cone, the margin sought, would be spent on the coupling.
  Never at a phase's ends: its last node is its event, held by each member's own row, which
  the shared joints can imply (in that closed chain, the rear spring's stop: two members' stop
  rows would be one row twice, a degenerate pair for an interior-point method); its first node
  is the previous phase's last through the event map;
- the spring stiffness, when it is optimized (one robot, one set of springs).

Each member keeps its own torques (the controller's feedback supplies the difference) and its
own passive motion. The objective is the weighted mean of the members' objectives (equal
weights by default: the expected COT over the scales). The nominal member (scale 1) is the gait
that is exported; the others are reported.

The class has the interface :func:`biped.control.optimize.solve.optimize` and
:func:`~biped.control.optimize.solve.optimize_gait` use (bounds, callbacks, ``with_slacks``,
``set_anchor``, ``cot_on_nodes``), so the staged solve, checkpoints and resume work unchanged.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from biped.control.optimize.nlp import GaitNLP, TranscriptionOptions, largest_violation, worst_rows
from biped.dynamics.model import BipedModel, mass_scaled_models

# what the members share besides the phase times: "motors", every actuated joint in single
# support; "all", in double support too; "swing", only the swing leg's (the stance hip then free
# per member: it carries the body on the springy stance leg)
SHARED = ("motors", "all", "swing")


def check_mass_scales(scales: Sequence[float]) -> tuple[float, ...]:
    """The scales sorted, with 1 (the nominal model) added; raises ValueError for a scale that is
    not a positive finite number, or a repeated one."""
    out = []
    for s in scales:
        s = float(s)
        if not (np.isfinite(s) and s > 0.0):
            raise ValueError(f"mass scales: each must be a positive number, got {s}")
        out.append(s)
    if len(set(out)) != len(out):
        raise ValueError(f"mass scales: {sorted(out)} repeats a scale")
    if 1.0 not in out:
        out.append(1.0)
    return tuple(sorted(out))


def parse_mass_scales(text: str) -> tuple[float, ...]:
    """``0.9,1.1`` -> (0.9, 1.0, 1.1) (see :func:`check_mass_scales`); a clear error for bad text."""
    try:
        values = [float(item) for item in text.split(",") if item.strip()]
    except ValueError:
        raise ValueError(f"--mass-scales: expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise ValueError(f"--mass-scales: expected comma-separated numbers, got {text!r}")
    return check_mass_scales(values)




class MultiPlantNLP:
    """The gait NLPs of several mass scales of one mechanism, sharing phase times and actuated joints.

    ``models`` are the members' robot models (e.g. :func:`mass_scaled_models`), ``scales`` their
    mass scales (one of them 1: the nominal member), ``weights`` the objective's weights (default
    equal, normalized to sum to 1), ``shared``: what they share besides the phase times (one of
    ``SHARED``, see the module doc). Variables: the members' vectors one after the other."""

    def __init__(self, models: Sequence[BipedModel], scales: Sequence[float], opts: TranscriptionOptions | None = None,
                 weights: Sequence[float] | None = None, shared: str = "motors"):
        scales = tuple(float(s) for s in scales)
        if len(models) != len(scales) or len(models) < 2:
            raise ValueError("MultiPlantNLP: one model per mass scale, at least two")
        if 1.0 not in scales:
            raise ValueError(f"MultiPlantNLP: the scales {scales} need the nominal 1 (the exported gait)")
        if len({m.name for m in models}) != 1:
            raise ValueError("MultiPlantNLP: the members must be one mechanism")
        self.scales = scales
        if shared not in SHARED:
            raise ValueError(f"MultiPlantNLP: shared must be one of {', '.join(SHARED)}, got {shared!r}")
        self.shared = shared
        self.opts = opts or TranscriptionOptions()
        self.members = [GaitNLP(m, self.opts) for m in models]
        w = np.ones(len(models)) if weights is None else np.asarray(weights, dtype=float)
        if w.shape != (len(models),) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
            raise ValueError(f"MultiPlantNLP: weights must be {len(models)} non-negative numbers, not all 0")
        self.weights = w / w.sum()
        # IPOPT's obj_scaling_factor is multiplied by this (optimize_gait): each member's power
        # slacks then see the gradient they have in a solve of that member alone (a weight of 1/3
        # would thin it, and the barrier inflates the slack pairs; see optimize.Stage.objective_scale)
        self.objective_scale = float(1.0 / self.weights[self.weights > 0].min())
        self.nominal_index = scales.index(1.0)
        self.nominal = self.members[self.nominal_index]
        self.bm = self.nominal.bm
        self.phases, self.instant, self.nv = self.nominal.phases, self.nominal.instant, self.nominal.nv
        self.stiffness_bounds = self.nominal.stiffness_bounds
        self.model_stiffness = self.nominal.model_stiffness
        self.offsets = np.cumsum([0] + [mb.n for mb in self.members])
        self.row_offsets = np.cumsum([0] + [mb.m for mb in self.members])
        self.n = int(self.offsets[-1])
        self.k_idx = None if self.nominal.k_idx is None else int(self.offsets[self.nominal_index] + self.nominal.k_idx)
        self.tag = (f"{self.bm.name}.mass-" + "-".join(f"{s:g}" for s in scales)  # checkpoint file names
                    + ("" if shared == "motors" else f"-{shared}"))
        self.lower = np.concatenate([mb.lower for mb in self.members])
        self.upper = np.concatenate([mb.upper for mb in self.members])
        self._build_coupling()
        self.cl = np.concatenate([mb.cl for mb in self.members] + [np.zeros(self.n_coupling)])
        self.cu = np.concatenate([mb.cu for mb in self.members] + [np.zeros(self.n_coupling)])
        self.m = len(self.cl)
        self.row_names = [f"x{s:g}:{name}" for s, mb in zip(scales, self.members) for name in mb.row_names]
        self.row_names += self.coupling_names
        rows, cols = [], []
        for k, mb in enumerate(self.members):
            r, c = mb.jacobianstructure()
            rows.append(np.asarray(r) + self.row_offsets[k])
            cols.append(np.asarray(c) + self.offsets[k])
        # each coupling row: +1 on the member's variable, -1 on the nominal's (see jacobian)
        rows.append(np.repeat(self.row_offsets[-1] + np.arange(self.n_coupling), 2))
        cols.append(np.column_stack([self._pairs_a, self._pairs_b]).ravel())
        self._jrows, self._jcols = np.concatenate(rows), np.concatenate(cols)

    # ---- coupling ---------------------------------------------------------------------------
    def shared_variables(self) -> tuple[list[int], list[str]]:
        """Indices in a member's vector of what every member shares, and their names: the
        durations, the actuated joints' node positions (see the module doc) and the stiffness."""
        nlp, bm, S = self.nominal, self.nominal.bm, self.opts.segments
        idx, names = [], []
        motors = [bm.joint_names[j] for j in bm.motor_indices]
        for p, ph in enumerate(self.phases):
            if self.instant[p]:
                continue
            idx.append(nlp.T_idx[p])
            names.append(f"T[{ph.name}]")
            if len(ph.contacts) > 1 and self.shared != "all":
                continue
            swing = [j for j in motors if "toe_" + j.split("_", 1)[1] not in ph.contacts]
            for i in range(1, S):
                for j in swing if self.shared == "swing" else motors:
                    if j in ph.locked:
                        continue
                    idx.append(int(nlp.X_idx[p][i][bm.idx(j)]))
                    names.append(f"q[{ph.name},{i}].{j}")
        if nlp.k_idx is not None:
            idx.append(nlp.k_idx)
            names.append("stiffness")
        return idx, names

    def hold_nominal(self, phases: list[tuple[float, np.ndarray]]) -> None:
        """Hold the nominal member's phase durations (s) and node torques (N m) at ``phases``,
        [(T, U)] per phase as :meth:`GaitNLP.unpack` gives them (U: (segments + 1, motors)): its
        bounds are set to them, so only the other members are solved for (and the nominal's
        states, which those torques determine up to the integrator's tolerance: a gait file's
        samples are an accurate re-integration, not the shooting integrator's nodes). The
        members of a gait already chosen (``biped optimize --hold-nominal``)."""
        nom, o = self.nominal, int(self.offsets[self.nominal_index])
        if len(phases) != len(nom.phases):
            raise ValueError(f"hold_nominal: {len(phases)} phases given, the schedule has {len(nom.phases)}")
        for p, (T, U) in enumerate(phases):
            it, iu = o + nom.T_idx[p], o + nom.U_idx[p]
            U = np.asarray(U, dtype=float)
            if U.shape != iu.shape:
                raise ValueError(f"hold_nominal: phase {nom.phases[p].name}'s torques are {U.shape}, not {iu.shape}")
            T = min(max(float(T), self.lower[it]), self.upper[it])  # an instant stays 0
            self.lower[it] = self.upper[it] = T
            U = np.clip(U, self.lower[iu], self.upper[iu])
            self.lower[iu] = U
            self.upper[iu] = U
        if not self.tag.endswith("-held"):  # its own checkpoints
            self.tag += "-held"

    def _build_coupling(self) -> None:
        idx, names = self.shared_variables()
        o0 = self.offsets[self.nominal_index]
        others = [k for k in range(len(self.scales)) if k != self.nominal_index]
        idx = np.asarray(idx, dtype=int)
        self._pairs_a = np.concatenate([self.offsets[k] + idx for k in others])  # the member's variable
        self._pairs_b = np.tile(o0 + idx, len(others))  # the nominal's
        self.coupling_names = [f"shared[x{self.scales[k]:g}].{nm}" for k in others for nm in names]
        self.n_coupling = len(self._pairs_a)

    # ---- members' parts ------------------------------------------------------------------------
    def member_z(self, z: np.ndarray, k: int | None = None) -> np.ndarray:
        """Member k's part of z (default the nominal member's: the exported gait)."""
        k = self.nominal_index if k is None else k
        return np.asarray(z)[self.offsets[k]: self.offsets[k + 1]]

    def with_slacks(self, z: np.ndarray, source=None, floor: float = 1e-4) -> np.ndarray:
        """A full variable vector with every member's power slacks at its powers (GaitNLP.with_slacks).

        ``source``: None or this NLP (z is a vector of this layout), another MultiPlantNLP of the
        same scales (e.g. the previous stage's), or a GaitNLP (z is one gait's vector: every
        member starts from it)."""
        if isinstance(source, GaitNLP):
            return np.concatenate([mb.with_slacks(z, source, floor) for mb in self.members])
        src = source or self
        if tuple(src.scales) != self.scales:
            raise ValueError(f"with_slacks: the source's mass scales {src.scales} differ from {self.scales}")
        return np.concatenate([mb.with_slacks(src.member_z(z, k), src.members[k], floor)
                               for k, mb in enumerate(self.members)])

    def set_anchor(self, z: np.ndarray, weight: float = 1.0) -> None:
        """Every member anchored at its part of z (GaitNLP.set_anchor)."""
        for k, mb in enumerate(self.members):
            mb.set_anchor(self.member_z(z, k), weight)

    def cot_on_nodes(self, z: np.ndarray) -> float:
        """The nominal member's COT on the nodes (Eq. 12)."""
        return self.nominal.cot_on_nodes(self.member_z(z))

    def member_cots(self, z: np.ndarray) -> dict[float, float]:
        """{mass scale: that member's COT on the nodes}."""
        return {s: mb.cot_on_nodes(self.member_z(z, k)) for k, (s, mb) in enumerate(zip(self.scales, self.members))}

    def stiffness(self, z: np.ndarray) -> float | None:
        return self.nominal.stiffness(self.member_z(z))

    # ---- IPOPT callbacks ------------------------------------------------------------------------
    def objective(self, z: np.ndarray) -> float:
        return float(sum(w * mb.objective(self.member_z(z, k))
                         for k, (w, mb) in enumerate(zip(self.weights, self.members))))

    def gradient(self, z: np.ndarray) -> np.ndarray:
        return np.concatenate([w * mb.gradient(self.member_z(z, k))
                               for k, (w, mb) in enumerate(zip(self.weights, self.members))])

    def constraints(self, z: np.ndarray) -> np.ndarray:
        z = np.asarray(z)
        parts = [mb.constraints(self.member_z(z, k)) for k, mb in enumerate(self.members)]
        return np.concatenate(parts + [z[self._pairs_a] - z[self._pairs_b]])

    def jacobianstructure(self):
        return self._jrows, self._jcols

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        parts = [mb.jacobian(self.member_z(z, k)) for k, mb in enumerate(self.members)]
        return np.concatenate(parts + [np.tile([1.0, -1.0], self.n_coupling)])

    def violation(self, z: np.ndarray) -> float:
        return largest_violation(self, z)

    def worst_rows(self, z: np.ndarray, k: int = 5) -> list[tuple[str, float]]:
        return worst_rows(self, z, k)


def multi_plant_factory(bm: BipedModel, scales: Sequence[float], weights: Sequence[float] | None = None,
                        shared: str = "motors", hold: list[tuple[float, np.ndarray]] | None = None):
    """A function opts -> MultiPlantNLP of bm's mechanism at these mass scales (models built once),
    for :func:`biped.control.optimize.solve.optimize_gait`'s ``make_nlp``; ``hold``: the nominal's phase
    durations and node torques to hold (:meth:`MultiPlantNLP.hold_nominal`), None: free."""
    scales = check_mass_scales(scales)
    models = mass_scaled_models(bm, scales)

    def make(opts: TranscriptionOptions) -> MultiPlantNLP:
        nlp = MultiPlantNLP(models, scales, opts, weights, shared)
        if hold is not None:
            nlp.hold_nominal(hold)
        return nlp

    return make
