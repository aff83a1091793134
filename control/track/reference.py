"""The gait file as a tracking reference, re-timed to the measured events.

:class:`GaitReference` holds, per phase of the schedule, the file's samples of q, v, the
feed-forward torque, and the accelerations and constraint forces that the file's own dynamics
give at each sample under that torque (:func:`biped.dynamics.phase.forward_dynamics`: m/s^2,
rad/s^2; toe forces in N, lock forces in N m / N). Finite differences of the samples would not
do: the samples are irregular near events and a stiff spring's acceleration changes within one. A
reference sample is looked up by *phase time*: the time since the phase began, measured on the
robot (the phase variable). Past the end of a file phase (the robot is late: the toe has not
touched down yet) q is extrapolated along the last velocity for at most ``extrapolate`` s, then
held; a is zero there.

:class:`PhaseTracker` follows the robot through the schedule from its sensors: a touch-down when
the swing toe's foot switch closes after it was seen open in the phase, a take-off when the
unloading toe's switch opens or when the file's phase time has run out (the controller then lifts
the toe itself), a knee lock or shin stop when its latch closes after it was seen open. It relabels the legs at each
step's end, like the simulator, so the controller works in canonical names (stance = left).
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass

import numpy as np

from biped.control.formats.gait import Gait
from biped.dynamics.model import BipedModel
from biped.dynamics.phase import forward_dynamics
from biped.robots.mechanisms import swap_name


class ReferenceError(ValueError):
    """The gait file does not fit the mechanism (names, schedule)."""


@dataclass(frozen=True)
class RefSample:
    q: np.ndarray  # m, rad (canonical names)
    v: np.ndarray  # m/s, rad/s
    a: np.ndarray  # m/s^2, rad/s^2
    tau: np.ndarray  # N m, full length
    forces: np.ndarray  # constraint forces of the phase's rows (N, N m)


class GaitReference:
    """Per-phase reference tables of a gait file (canonical names: the file's step has the left leg in stance)."""

    def __init__(self, bm: BipedModel, gait: Gait, extrapolate: float = 0.02):
        if gait.mechanism != bm.name or tuple(gait.joints) != tuple(bm.joint_names):
            raise ReferenceError(f"gait file is for {gait.mechanism} with joints {gait.joints}, not {bm.name} "
                                 f"with {bm.joint_names}")
        names = [p.name for p in bm.mechanism.phases]
        if [p.name for p in gait.phases] != names:
            raise ReferenceError(f"gait phases {[p.name for p in gait.phases]} are not {bm.name}'s schedule {names}")
        n = bm.nv
        data = bm.create_data()
        ts, tables, rows = [], [], []
        for k, ph in enumerate(gait.phases):
            cset = bm.mechanism.phases[k].constraints
            acc = [forward_dynamics(bm, data, q, v, tau, cset) for q, v, tau in zip(ph.q, ph.v, ph.tau)]
            a = np.array([r.qdd for r in acc]).reshape(len(ph.t), n)
            f = np.array([r.forces for r in acc]).reshape(len(ph.t), cset.rows)
            ts.append(ph.t - ph.t[0])
            tables.append(np.hstack([ph.q, ph.v, a, ph.tau, f]))
            rows.append(cset.rows)
        self._index(bm, gait, ts, tables, rows, extrapolate)

    @classmethod
    def from_tables(cls, bm: BipedModel, gait: Gait, t: list[np.ndarray], tables: list[np.ndarray],
                    rows: list[int], extrapolate: float = 0.02, mass_scale: float = 1.0) -> "GaitReference":
        """A reference of given tables (per phase: phase times in s, rows q | v | a | tau | forces),
        e.g. a blend of gaits (:mod:`biped.control.track.mass_schedule`); ``gait`` is the file it stands
        for (first samples, energy), ``mass_scale`` the link-mass scale its torques and forces are for."""
        out = cls.__new__(cls)
        out._index(bm, gait, t, tables, rows, extrapolate, mass_scale)
        return out

    def _index(self, bm: BipedModel, gait: Gait, t: list[np.ndarray], tables: list[np.ndarray], rows: list[int],
               extrapolate: float, mass_scale: float = 1.0) -> None:
        """Keep the tables and build the lookups the ticks use."""
        self.bm, self.gait = bm, gait
        self.extrapolate = float(extrapolate)
        self.mass_scale = float(mass_scale)  # the link-mass scale the torques and forces are for
        n = bm.nv
        self.nv = n
        data = bm.create_data()
        self.t: list[np.ndarray] = list(t)  # s since the phase start
        self.table: list[np.ndarray] = list(tables)  # (N, 4 n + rows): q | v | a | tau | forces
        self.rows: list[int] = list(rows)
        self.duration = [float(tk[-1]) for tk in self.t]
        # (x, z) of toe_left at each phase's first sample, m; the hip x minus it at each sample, m
        self.stance_toe = [bm.toe_position(data, tab[0, :n], "toe_left") for tab in self.table]
        ix = bm.idx("base_x")
        self.hip_ahead = [tab[:, ix] - st[0] for tab, st in zip(self.table, self.stance_toe)]
        self._zero_a = np.zeros(n)
        # plain lists for the per-tick lookups: bisect on a list costs ~0.3 us, np.searchsorted ~3 us
        self._t_list = [tk.tolist() for tk in self.t]
        self._hip_list = [x.tolist() for x in self.hip_ahead]
        self._end_hip_speed = [float(tab[-1, n + ix]) for tab in self.table]
        # row i - row (i - 1) of each table: the lookup interpolates with one subtraction fewer (~0.7 us),
        # the same differences it would take
        self._step = [np.diff(tab, axis=0) for tab in self.table]

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The file's first sample (canonical = physical at step 0)."""
        _, q, v = self.phase_start(0)
        return q, v

    def phase_start(self, k: int) -> tuple[float, np.ndarray, np.ndarray]:
        """The first sample of phase k: its time (s, the file's clock), q and v (canonical = physical at step 0)."""
        ph = self.gait.phases[k]
        return float(ph.t[0]), ph.q[0].copy(), ph.v[0].copy()

    def phase_index(self, name: str) -> int:
        """The index of the schedule's phase ``name`` (ReferenceError naming the phases if unknown)."""
        names = [p.name for p in self.gait.phases]
        if name not in names:
            raise ReferenceError(f"{self.bm.name} has no phase {name!r}; its phases are {', '.join(names)}")
        return names.index(name)

    def row(self, k: int, s: float) -> np.ndarray:
        """The raw table row of phase k at phase time s (s): q | v | a | tau | forces, interpolated.

        A new array each call (the caller may change it in place).
        """
        tl, tab = self._t_list[k], self.table[k]  # the list: comparing Python floats costs less
        n = self.nv
        if s <= 0.0 or len(tl) == 1:
            return tab[0].copy()
        if s >= tl[-1]:
            out = tab[-1].copy()
            over = min(s - tl[-1], self.extrapolate)
            out[:n] += over * out[n: 2 * n]
            out[2 * n: 3 * n] = 0.0
            return out
        i = bisect_right(tl, s)
        w = (s - tl[i - 1]) / (tl[i] - tl[i - 1])
        return tab[i - 1] + w * self._step[k][i - 1]  # = a + w (b - a), a and b the rows around s

    def phase_time_from_hip(self, k: int, hip_ahead: float) -> float:
        """The phase time (s) at which the file's hip is ``hip_ahead`` m ahead of the stance toe.

        The hip advances monotonically over the stance toe in every phase of a forward gait, so this
        is a phase variable that follows the robot rather than the clock. Before the first sample it
        is 0; past the last it extends along the last sample's hip speed.
        """
        x, t = self._hip_list[k], self._t_list[k]
        if len(t) == 1 or hip_ahead <= x[0]:
            return 0.0
        if hip_ahead >= x[-1]:
            speed = self._end_hip_speed[k]
            return t[-1] + (hip_ahead - x[-1]) / speed if speed > 1e-6 else t[-1]
        i = bisect_right(x, hip_ahead)  # x[i-1] <= hip_ahead < x[i]
        x0, x1 = x[i - 1], x[i]
        return t[i - 1] + (hip_ahead - x0) / (x1 - x0) * (t[i] - t[i - 1]) if x1 > x0 else t[i - 1]

    def sample(self, k: int, s: float) -> RefSample:
        r = self.row(k, s)
        n = self.nv
        return RefSample(r[:n], r[n: 2 * n], r[2 * n: 3 * n], r[3 * n: 4 * n], r[4 * n:])

    @property
    def mean_abs_power(self) -> float:
        """W: the file's motor work (Eq. 11) over its period."""
        return self.gait.energy / self.gait.period


class PhaseTracker:
    """Which phase of the schedule the robot is in, from its sensors, and since when.

    ``k`` is the phase index, ``step`` the step count (odd steps have the legs relabelled),
    ``t_start`` the measured time (s) at which phase ``k`` began.
    """

    def __init__(self, bm: BipedModel, reference: GaitReference, k: int = 0, t0: float = 0.0):
        self.bm, self.ref = bm, reference
        self.phases = bm.mechanism.phases
        self.k, self.step, self.t_start = k, 0, float(t0)
        self.armed = False  # the phase's end target was seen not yet there (toe open, joint unlatched)
        self.transitions: list[tuple[float, int, str, str]] = []  # (t, step, phase left, cause)
        self._swapped: dict[frozenset[str], frozenset[str]] = {}

    def canonical(self, names: frozenset[str]) -> frozenset[str]:
        """A sensor set (physical names) in canonical names: legs swapped on odd steps."""
        if not self.step % 2:
            return names
        out = self._swapped.get(names)
        if out is None:  # at most 2^(toes + joints) sets: memoized, the tick then costs a dict lookup
            out = self._swapped[names] = frozenset(swap_name(x) for x in names)
        return out

    def update(self, t: float, contacts: frozenset[str], latched: frozenset[str]) -> bool:
        """Advance through every phase whose end the sensors (physical names) show; True if the phase changed."""
        c, lk = self.canonical(contacts), self.canonical(latched)
        changed = False
        for _ in range(len(self.phases) + 1):
            cause = self._end_cause(t, c, lk)
            if cause is None:
                break
            self.advance(t, cause)
            c, lk = self.canonical(contacts), self.canonical(latched)
            changed = True
        return changed

    def _end_cause(self, t: float, c: frozenset[str], lk: frozenset[str]) -> str | None:
        """Why the current phase has ended (canonical sensor sets), or None.

        A touch-down needs its toe's switch to close after it was seen open in this phase, a
        knee lock or shin stop its latch to close after it was seen open: at a step's end the
        toe that is about to swing is still on the ground and its knee may still be locked.
        """
        end = self.phases[self.k].end
        if end.kind == "touch_down":
            if end.target not in c:
                self.armed = True
                return None
            return "switch" if self.armed else None
        if end.kind == "take_off":
            if end.target not in c:
                return "switch"
            return "reference" if t - self.t_start >= self.ref.duration[self.k] else None
        if end.target not in lk:
            self.armed = True
            return None
        return "latch" if self.armed else None

    def advance(self, t: float, cause: str) -> None:
        """Leave the current phase at time t (s) for the schedule's next one (a new step after the last)."""
        self.transitions.append((t, self.step, self.phases[self.k].name, cause))
        self.k += 1
        if self.k == len(self.phases):
            self.k = 0
            self.step += 1
        self.t_start = t
        self.armed = False
