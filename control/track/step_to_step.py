"""A step-to-step controller over the 1 kHz whole-body QP: event-based updates of the reference.

**Method.** Once per step, at the touch-down section (:mod:`biped.control.track.return_map`),
the controller measures the state, takes its reduced coordinates x on the section and sets the
parameters p of what the next step tracks by a discrete LQR gain on the linearized return map,

    x_{i+1} - x_t = A (x_i - x_t) + B p_i,     p_i = clip(-K (x_i - x_t), +-p_max),

A and B the Jacobians of the *closed-loop* return map (plant + QP) with respect to the section
state and to p, by central differences (:mod:`biped.experiments.stability`), x_t the closed-loop
fixed point (one Newton step from the gait's section state). This is event-based control in the
sense of Grizzle, Westervelt et al. (the hybrid zero dynamics' event-based update of the
virtual constraints' parameters, once per step, on the linearized Poincare map, Feedback Control
of Dynamic Bipedal Robot Locomotion, ch. 4) and Hobbelen and Wisse's gait sensitivity (the
sensitivity of the step-to-step map to the step's parameters, closed by a discrete gain); and
it keeps the continuous controller untouched: the QP still tracks a reference, now one shaped
per step. Why this one: the QP already makes the continuous motion follow whatever reference it
is given (and keeps the friction cone and torque limits as hard rows), so the orbit's
instability is a step-to-step one, of a low-dimensional map (4 to 9 coordinates), which a
linear gain on the map's own Jacobians addresses directly; a DLQR gain (not deadbeat) keeps the
updates small where B is weak in some direction, and the clip bounds them where the
linearization ends.

**The parameters** are offsets of the motors' joint references (hips and knees, canonical
names of the section's step, relabelled after the step's end), each shaped over the section
to section interval of the nominal duration T by the bump w(s) = sin^2(pi s), s = (t - t_i) / T
(q_ref += p w, v_ref += p w' / T, a_ref += p w'' / T^2). The bump starts and ends at zero with
zero slope: the reference stays continuous at the update and at the next section, so the update
adds no torque step (the QP's cone and limits are not stressed by it).

**Cost.** The update (a chart projection and a small matrix-vector product: 78 us p50 measured
in a walk on the loaded 2-core machine) runs once per step in the loop's slack after a tick's
torque is out (:meth:`StepToStep.after_tick`), not in the tick's timing; inside the tick, the
reference lookup adds the bump and one product into a scratch array while the bump is active
(measured +15 us on the same loaded machine, where the plain lookup took 9 us; a few us unloaded).

**Measurement.** The controller senses the touch-down at the first tick after it (up to one
tick late): the positions are taken back half a tick along the measured velocity, the mean delay.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from biped.control.track.reference import GaitReference
from biped.dynamics.model import BipedModel


@dataclass
class StepToStepGain:
    """The step-to-step controller of one gait: the section's chart, the target and the gain."""

    mechanism: str
    section_phase: int
    joints: tuple[str, ...]  # the joints whose reference the parameters offset (canonical)
    duration: float  # s, the nominal section-to-section time (the bump's length)
    q_star: np.ndarray  # the chart's origin (canonical section state)
    v_star: np.ndarray
    Bq: np.ndarray  # (n, dq)
    Bv: np.ndarray  # (n, dv)
    x_target: np.ndarray  # the closed-loop fixed point in the chart (d)
    K: np.ndarray  # (m, d), p = -K (x - x_target)
    p_max: float = 0.05  # rad: each offset is clipped to +- this

    def coords(self, bm: BipedModel, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        dq = q - self.q_star
        dq[bm.idx("base_x")] = 0.0
        return np.concatenate([self.Bq.T @ dq, self.Bv.T @ (v - self.v_star)])

    def to_dict(self) -> dict:
        return {"mechanism": self.mechanism, "section_phase": self.section_phase, "joints": list(self.joints),
                "duration": self.duration, "p_max": self.p_max,
                "q_star": self.q_star.tolist(), "v_star": self.v_star.tolist(), "Bq": self.Bq.tolist(),
                "Bv": self.Bv.tolist(), "x_target": self.x_target.tolist(), "K": self.K.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "StepToStepGain":
        n = len(d["q_star"])
        return cls(d["mechanism"], int(d["section_phase"]), tuple(d["joints"]), float(d["duration"]),
                   np.asarray(d["q_star"], float), np.asarray(d["v_star"], float),
                   np.asarray(d["Bq"], float).reshape(n, -1), np.asarray(d["Bv"], float).reshape(n, -1),
                   np.asarray(d["x_target"], float), np.asarray(d["K"], float).reshape(-1, len(d["x_target"])),
                   float(d["p_max"]))


def bump(s: float) -> tuple[float, float, float]:
    """w, dw/ds, d2w/ds2 of sin^2(pi s) on [0, 1] (0 outside)."""
    if not 0.0 < s < 1.0:
        return 0.0, 0.0, 0.0
    c, sn = math.cos(2 * math.pi * s), math.sin(2 * math.pi * s)
    return 0.5 * (1.0 - c), math.pi * sn, 2.0 * math.pi ** 2 * c


class OffsetReference(GaitReference):
    """A :class:`GaitReference` whose rows carry the step-to-step offsets (the same tables, shared)."""

    @classmethod
    def of(cls, base: GaitReference) -> "OffsetReference":
        out = cls.__new__(cls)
        out.__dict__.update(base.__dict__)
        out.now = 0.0  # s, the time of the coming tick (set by the step-to-step controller)
        out.t_sec = -math.inf
        out.duration_s2s = 1.0
        out.k_sec = 0
        out.off = np.zeros(base.nv)  # offsets in the section step's canonical names
        out.off_next = np.zeros(base.nv)  # ... relabelled for the step after it
        out.active = False
        out._coef = np.zeros((3, 1))  # w, w' / T, w'' / T^2 of the tick (scratch, no allocation per tick)
        out._tmp = np.zeros((3, base.nv))
        return out

    def set_offsets(self, off: np.ndarray, t_sec: float, duration: float, k_sec: int, perm: np.ndarray) -> None:
        self.off = np.asarray(off, dtype=float).copy()
        self.off_next = self.off[perm]
        self.t_sec, self.duration_s2s, self.k_sec = float(t_sec), float(duration), int(k_sec)
        self.active = bool(np.any(self.off))

    def row(self, k: int, s: float) -> np.ndarray:
        out = GaitReference.row(self, k, s)
        if self.active:
            T = self.duration_s2s
            w, dw, ddw = bump((self.now - self.t_sec) / T)
            if w or dw or ddw:
                c, tmp = self._coef, self._tmp
                c[0, 0], c[1, 0], c[2, 0] = w, dw / T, ddw / (T * T)
                np.multiply(c, self.off if k >= self.k_sec else self.off_next, out=tmp)
                out[: 3 * self.nv] += tmp.ravel()  # q, v, a: the rows' first 3 n entries
        return out


class StepToStep:
    """The step-to-step controller at run time: give :attr:`reference` to the whole-body controller,
    call :meth:`after_tick` after each tick's torque is out. ``fixed``: constant parameters
    applied at every section instead of the feedback (to measure B)."""

    def __init__(self, bm: BipedModel, reference: GaitReference, gain: StepToStepGain | None = None,
                 fixed: np.ndarray | None = None, control_dt: float = 1e-3, joints: tuple[str, ...] | None = None,
                 section_phase: int | None = None, duration: float | None = None):
        if gain is None and fixed is None:
            raise ValueError("a step-to-step controller needs a gain or fixed parameters")
        self.bm, self.gain, self.fixed = bm, gain, None if fixed is None else np.asarray(fixed, float)
        self.reference = OffsetReference.of(reference)
        self.joints = gain.joints if gain is not None else tuple(joints)
        self.idx = np.array([bm.idx(j) for j in self.joints], dtype=int)
        self.k_sec = gain.section_phase if gain is not None else int(section_phase)
        self.duration = gain.duration if gain is not None else float(duration)
        self.dt = float(control_dt)
        self.P = bm.swap_permutation
        self._last: tuple[int, int] | None = None
        self.updates: list[dict] = []  # per section: t, x (chart), p

    def after_tick(self, t: float, q: np.ndarray, v: np.ndarray, ctrl) -> None:
        """After the tick at t (s) with measured (q, v) (physical): at a new section, the update."""
        tr = ctrl.tracker
        key = (tr.step, tr.k)
        if key != self._last and tr.k == self.k_sec:
            # a start at the section is at its instant; a sensed touch-down is 0 to 1 tick old
            self._update(t, q, v, tr.step, 0.0 if self._last is None else 0.5 * self.dt)
        self._last = key
        self.reference.now = t + self.dt

    def _update(self, t: float, q: np.ndarray, v: np.ndarray, step: int, late: float) -> None:
        if step % 2:
            q, v = q[self.P], v[self.P]
        q = q - late * v if late else q  # back to the touch-down (the switch closed in the last tick)
        if self.fixed is not None:
            x, p = None, self.fixed
        else:
            g = self.gain
            x = g.coords(self.bm, q, v)
            p = np.clip(-g.K @ (x - g.x_target), -g.p_max, g.p_max)
        off = np.zeros(self.bm.nv)
        off[self.idx] = p
        self.reference.set_offsets(off, t, self.duration, self.k_sec, self.P)
        self.updates.append({"t": float(t), "step": int(step), "p": [float(a) for a in p],
                             "x": None if x is None else [float(a) for a in x]})
