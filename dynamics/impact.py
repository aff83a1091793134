"""Plastic impact maps from the constraint Jacobian of the post-event constraint set.

With ``J`` the rows of the constraint set held through the impact (new contact, held contacts,
locks), the post-impact velocity and the impulses solve

    M (v+ - v-) = J^T Lambda,      J v+ = 0

(configuration unchanged). ``Lambda`` is in N s for toe rows (world x, z) and N m s / N s for
lock rows. Kinetic energy can only be lost: the map is the projection of v- onto the constraint
manifold in the metric M.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pinocchio as pin

from biped.dynamics.contact import FrictionCone
from biped.dynamics.model import BipedModel
from biped.dynamics.phase import SingularConstraintError, phase_solver, row_names
from biped.robots.mechanisms import ConstraintSet


class ImpactError(RuntimeError):
    """The impact cannot happen as modelled (adhesive impulse, toe driven into the ground, ...)."""


@dataclass(frozen=True)
class ImpactResult:
    v_plus: np.ndarray  # post-impact velocity (m/s, rad/s)
    impulse: np.ndarray  # Lambda, per constraint row (N s, N m s)
    rows: tuple[str, ...]  # row names of Lambda
    kinetic_before: float  # J
    kinetic_after: float  # J

    @property
    def energy_loss(self) -> float:
        """J, kinetic energy absorbed by the impact (>= 0)."""
        return self.kinetic_before - self.kinetic_after

    def toe_impulse(self, toe: str) -> np.ndarray:
        """Impulse on ``toe`` (N s, world x and z)."""
        i = self.rows.index(f"{toe}.x")
        return self.impulse[i: i + 2]

    def friction_ratio(self, toe: str) -> float:
        """|L_x| / L_z of a toe's impulse (inf when L_z <= 0); the toe slides if it exceeds mu."""
        return FrictionCone.ratio_of(*self.toe_impulse(toe))

    def lock_impulse(self, joint: str) -> float:
        return float(self.impulse[self.rows.index(joint)])

    @property
    def held_toes(self) -> tuple[str, ...]:
        """The toes the impact held (those with impulse rows)."""
        return tuple(r[:-2] for r in self.rows if r.endswith(".z"))


def impact_map(bm: BipedModel, data: pin.Data, q: np.ndarray, v_minus: np.ndarray, cset: ConstraintSet) -> ImpactResult:
    """Plastic impact onto the constraint set ``cset`` at configuration q."""
    n = bm.nv
    try:  # one LAPACK solve on the set's prepared KKT matrix (phase.PhaseSolver.impact)
        M, sol = phase_solver(bm, cset).impact(data, q, v_minus)
    except SingularConstraintError as exc:
        raise SingularConstraintError(f"singular impact system for {row_names(cset)}: {exc}") from exc
    v_plus = sol[:n]
    impulse = -sol[n:]
    ke0 = 0.5 * float(v_minus @ M @ v_minus)
    ke1 = 0.5 * float(v_plus @ M @ v_plus)
    return ImpactResult(v_plus, impulse, _row_names(cset), ke0, ke1)


@lru_cache(maxsize=256)
def _row_names(cset: ConstraintSet) -> tuple[str, ...]:
    return tuple(row_names(cset))


@dataclass(frozen=True)
class PushResponse:
    """What a horizontal hip impulse does to one held toe, per N s of impulse (+ forward).

    ``held``: the ground impulse on the toe (world x, z; N s per N s) if the toe is held through
    the push (the plastic impact with the push on base_x, :meth:`biped.dynamics.plant.Plant.push`);
    ``free_vz``: the toe's vertical velocity change (m/s per N s) if the ground let it go (the
    locked joints held).
    Both are linear in the impulse and depend on the configuration only. A forward push is
    admissible held when ``held`` lies in the friction cone; a backward one then needs the ground
    to pull (-``held``), so the toe lets go, which is admissible when it rises: ``free_vz <= 0``.
    """

    held: np.ndarray
    free_vz: float

    def friction_ratio(self) -> float:
        """|L_x| / L_z of the forward push's held impulse (inf when it would pull)."""
        return FrictionCone.ratio_of(self.held[0], self.held[1])


def push_response(bm: BipedModel, data: pin.Data, q: np.ndarray, cset: ConstraintSet, toe: str) -> PushResponse:
    """The response of held ``toe`` (one of ``cset.contacts``) to a unit forward impulse on base_x
    at configuration q, with ``cset`` (contacts and locks) held: see :class:`PushResponse`."""
    if toe not in cset.contacts:
        raise ValueError(f"push_response: {toe} is not held by {cset.contacts}")
    M = pin.crba(bm.model, data, q)
    e = np.zeros(bm.nv)
    e[bm.idx("base_x")] = 1.0
    dv = np.linalg.solve(M, e)
    held = impact_map(bm, data, q, dv, cset).toe_impulse(toe).copy()
    # let go, the toe moves with everything else of cset held: the locked joints stay locked (a
    # locked knee or a swing shin at its stop is not freed by the push, as in the plant's release)
    free = impact_map(bm, data, q, dv, ConstraintSet(tuple(c for c in cset.contacts if c != toe), cset.locked))
    Jz = pin.getFrameJacobian(bm.model, data, bm.toe_frame[toe], pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[2]
    return PushResponse(held, float(Jz @ free.v_plus))  # impact_map ran the kinematics at q


def touch_down_map(
    bm: BipedModel,
    data: pin.Data,
    q: np.ndarray,
    v_minus: np.ndarray,
    cset: ConstraintSet,
    new_toe: str,
    released_toes: tuple[str, ...] = (),
    stop_joints: tuple[str, ...] = (),
    tol: float = 1e-9,
    impulse_tol: float = 1e-9,
    release_pulled: bool = False,
) -> tuple[ImpactResult, ConstraintSet]:
    """Touch-down of ``new_toe``: a plastic impact onto ``cset`` with the checks the model needs.

    - Every contact held through the impact must get a non-negative normal impulse (N s, down to
      ``-impulse_tol``): a negative one would mean the ground pulls the toe (an adhesive impact),
      an :class:`ImpactError`. Behind a springy leg the held toe's impulse is zero by design (only
      the new leg's lower shin is stopped), so a closed loop may pass a tolerance for its drift.
    - Whether the new toe's impulse lies in the friction cone is the caller's check
      (:meth:`ImpactResult.friction_ratio`): the simulator flags an impact that would slide.
    - A toe released at the impact (``released_toes``, e.g. the old stance toe of semi_compass)
      must not be driven into the ground: its post-impact vertical velocity must be >= 0, else
      :class:`ImpactError` (the instantaneous support transfer does not hold).
    - A shin at its hard stop (``stop_joints``, compression 0) that the impact would pull beyond
      the stop (negative post-impact rate) is held at the stop instead: the map is recomputed
      with that joint locked, and the returned set says so.
    - With ``release_pulled``, a held toe other than ``new_toe`` that would be pulled is released
      instead (the unilateral-contact solution, as in :func:`release_pulled_toes`): the returned
      set lacks it, and it must leave the ground like ``released_toes``.

    Returns the result and the constraint set that was actually held.
    """
    held = cset
    hopped: tuple[str, ...] = ()
    for _ in range(len(stop_joints) + len(cset.contacts) + 1):
        res = impact_map(bm, data, q, v_minus, held)
        pulled = [j for j in stop_joints if j not in held.locked and res.v_plus[bm.idx(j)] < -tol]
        if pulled:
            held = ConstraintSet(held.contacts, held.locked + tuple(pulled))
            continue
        toe = _most_pulled(res, held.contacts, (new_toe,), impulse_tol) if release_pulled else None
        if toe is None:
            break
        held = ConstraintSet(tuple(c for c in held.contacts if c != toe), held.locked)
        hopped += (toe,)
    _check_contact_impulses(bm, res, held.contacts, f"touch-down of {new_toe}", impulse_tol)
    _check_released_toes(bm, data, q, res, released_toes + hopped, f"touch-down of {new_toe}", tol)
    return res, held


def _most_pulled(res: ImpactResult, contacts: tuple[str, ...], keep: tuple[str, ...], impulse_tol: float) -> str | None:
    """The held toe (not in ``keep``) whose normal impulse is the most negative below -impulse_tol (N s), or None."""
    worst, toe = -impulse_tol, None
    for c in contacts:
        lam_z = float(res.toe_impulse(c)[1])
        if c not in keep and lam_z < worst:
            worst, toe = lam_z, c
    return toe


def release_pulled_toes(bm: BipedModel, data: pin.Data, q: np.ndarray, v_minus: np.ndarray, cset: ConstraintSet,
                        tol: float = 1e-9, impulse_tol: float = 1e-9) -> ImpactResult:
    """The plastic impact onto ``cset`` with unilateral contacts: a toe the ground would have to pull lets go.

    A held toe whose normal impulse would be below ``-impulse_tol`` (N s) is released instead, the
    most pulled one first, and the map is recomputed without it, until every held toe pushes: the
    solution of the impact's complementarity conditions (a released toe has zero impulse and
    leaves the ground). E.g. semi_telescopic's front toe at the rear spring's stop strike sits
    behind its own free spring: the strike loads it by ~1e-4 N s of either sign, and where the
    ground would pull, the 0.1 kg lower shin hops until its spring presses it down again.

    Each released toe must leave the ground (post-impact vz >= -tol, m/s), else
    :class:`ImpactError`. :attr:`ImpactResult.held_toes` says which toes the result holds.
    """
    held = cset
    released: tuple[str, ...] = ()
    for _ in range(len(cset.contacts) + 1):
        res = impact_map(bm, data, q, v_minus, held)
        toe = _most_pulled(res, held.contacts, (), impulse_tol)
        if toe is None:
            break
        held = ConstraintSet(tuple(c for c in held.contacts if c != toe), held.locked)
        released += (toe,)
    _check_released_toes(bm, data, q, res, released, "the impact", tol)
    return res


def _check_released_toes(bm: BipedModel, data: pin.Data, q: np.ndarray, res: ImpactResult,
                         released_toes: tuple[str, ...], what: str, tol: float) -> None:
    """A toe released by an impact must leave the ground: post-impact vz >= -tol (m/s)."""
    if not released_toes:
        return
    pin.computeJointJacobians(bm.model, data, q)
    pin.updateFramePlacements(bm.model, data)
    for toe in released_toes:
        Jz = pin.getFrameJacobian(bm.model, data, bm.toe_frame[toe], pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[2]
        vz = float(Jz @ res.v_plus)
        if vz < -tol:
            raise ImpactError(
                f"{bm.name}: {what} would drive {toe} into the ground (vz = {vz:.4g} m/s); "
                "the instantaneous release of that toe does not hold at this state"
            )


def lock_map(
    bm: BipedModel, data: pin.Data, q: np.ndarray, v_minus: np.ndarray, cset: ConstraintSet, joint: str,
    tol: float = 1e-9, impulse_tol: float = 1e-9, released_toes: tuple[str, ...] = (), release_pulled: bool = False,
) -> ImpactResult:
    """Knee strike or shin stop strike: the joint reaches its lower limit and is held there.

    The lock impulse must push the joint back into its range (>= 0); otherwise the joint was not
    moving into its stop and the event is an :class:`ImpactError`. Every toe held through the
    strike must get a non-negative normal impulse (N s, down to ``-impulse_tol``), as at a
    touch-down: a springy shin that reaches its stop while its toe is on the ground and the leg
    still extends jerks the lower shin up, and the ground would have to pull it down (an
    :class:`ImpactError`; the toe would leave the ground at the strike instead).

    That is what a schedule models with ``released_toes``: toes on the ground before the strike
    and not held by ``cset`` (a springy leg whose stop strike is its take-off). Each must leave the
    ground, post-impact vz >= -tol (m/s), else :class:`ImpactError`.

    With ``release_pulled`` a held toe that would be pulled is released instead
    (:func:`release_pulled_toes`; the result's :attr:`~ImpactResult.held_toes` lacks it).
    """
    if release_pulled:
        res = release_pulled_toes(bm, data, q, v_minus, cset, tol=tol, impulse_tol=impulse_tol)
    else:
        res = impact_map(bm, data, q, v_minus, cset)
    lam = res.lock_impulse(joint)
    if lam < -tol:
        raise ImpactError(f"{bm.name}: lock of {joint} needs an impulse out of its stop ({lam:.4g})")
    _check_contact_impulses(bm, res, res.held_toes, f"lock of {joint}", impulse_tol)
    _check_released_toes(bm, data, q, res, released_toes, f"lock of {joint}", tol)
    return res


def _check_contact_impulses(bm: BipedModel, res: ImpactResult, contacts: tuple[str, ...], what: str,
                            tol: float) -> None:
    """Held toes need a non-negative normal impulse."""
    for toe in contacts:
        lam_z = res.toe_impulse(toe)[1]
        if lam_z < -tol:
            raise ImpactError(f"{bm.name}: {what} needs a pulling ground impulse {lam_z:.4g} N s on {toe}")


def event_map(bm: BipedModel, data: pin.Data, k: int, q: np.ndarray, v_minus: np.ndarray,
              impulse_tol: float = 1e-9, release_pulled: bool = False,
              airborne: tuple[str, ...] = ()) -> ImpactResult | None:
    """The map of the event that ends phase ``k`` of the mechanism's schedule, at (q, v-).

    ``None`` for a take-off (no impulse: the velocity is unchanged). A touch-down is checked as in
    :func:`touch_down_map` and its new toe's impulse must also lie in the friction cone; a lock
    as in :func:`lock_map`. Toes in contact before the event that its impact set does not hold
    are released by it (they must lift). With ``release_pulled`` a held toe the impact would pull
    is released too (the result's :attr:`~ImpactResult.held_toes` says which toes it holds).
    ``airborne``: toes of the schedule's contacts that are off the ground at the event (after a
    hop): the impact does not hold them. Raises :class:`ImpactError` where the event cannot happen as modelled.
    """
    mech = bm.mechanism
    phase = mech.phases[k]
    ev = phase.end
    if ev.kind == "take_off":
        return None
    cset = mech.impact_constraints(k)
    if airborne:
        cset = ConstraintSet(tuple(c for c in cset.contacts if c not in airborne), cset.locked)
    released = tuple(c for c in phase.contacts if c not in cset.contacts and c not in airborne)
    if ev.kind == "touch_down":
        stops = tuple(j for j in phase.locked if j.startswith("shin_") and j not in cset.locked)
        res, _held = touch_down_map(bm, data, q, v_minus, cset, ev.target, released, stops,
                                    impulse_tol=impulse_tol, release_pulled=release_pulled)
        ratio = res.friction_ratio(ev.target)
        if ratio > bm.cone.held:
            raise ImpactError(
                f"{bm.name}: touch-down of {ev.target} needs a tangential impulse {ratio:.3g} times its normal "
                f"impulse, outside the friction cone (mu = {bm.friction}): the toe would slide"
            )
        return res
    return lock_map(bm, data, q, v_minus, cset, ev.target, impulse_tol=impulse_tol, released_toes=released,
                    release_pulled=release_pulled)
