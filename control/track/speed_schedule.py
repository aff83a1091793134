"""Speed on command: a walk through a gait library over speed, the gait switched at touch-downs.

**The command** (``biped track --speed``) is a speed, then changes ``speed@time``:
``0.4,0.8@5,0.5@10`` walks at 0.4 m/s, at 0.8 m/s from t = 5 s, at 0.5 m/s from t = 10 s (m/s,
s of the plant's clock; the times strictly increasing). :func:`parse_speed_command` reads it.

**The library** of a mechanism is its committed gait (0.6 m/s, ``gaits/<mechanism>.json``) and the
periodic minimum-COT gaits of ``gaits/library/<mechanism>/*.json`` (0.4 to 0.8 m/s, built by
``scripts/make_library.sh``, each warm-started from its neighbour): :func:`library_gaits`.

**The switch.** At each touch-down section (the first tick of the phase the touch-down starts,
:func:`biped.control.track.return_map.section_phase`) the schedule looks up the commanded speed
and moves the tracked reference *one rung* of a ladder towards the library gait nearest to it:
the ladder is the library's gaits and, between neighbours, ``rungs - 1`` blends of the two
(:func:`blend`; default one, the 1/2-1/2 blend: 0.05 m/s rungs), each rung walked ``hold`` steps
at least. The whole-body controller then tracks the new rung from that phase's start
(:meth:`WholeBodyController.use_reference`), the work done off the tick after the torque is out.
Why library gaits for steady walking and blends only on the way: every library gait is a
dynamically consistent periodic orbit (its torques, forces and passive motion agree), a blend of
two of them is not (its feed-forward torques do not produce its motion exactly, its toe forces
need not lie in the cone), so a steady walk on a blend would have the QP absorb that defect at
every step; passed through for a step, a blend halves the jump of the reference at each switch
(the robot arrives at the new rung's section with the previous rung's state), which the QP's
feedback absorbs. A commanded speed between library speeds walks at the nearest library gait (the
record shows both).

The record (``biped-track/1``, key ``speed_command``) holds per step (section to section) the
commanded speed, the speed of the gait tracked and the achieved speed (the hip's advance over the
step's duration, m/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biped.control.formats.gait import Gait, read_gait
from biped.control.track.reference import GaitReference
from biped.control.track.return_map import section_phase
from biped.dynamics.model import BipedModel
from biped.robots.paths import committed_gait, gaits_dir

#: steps each rung of the ladder is walked at least before the next switch
HOLD_STEPS = 1
#: rungs of the switch between two neighbouring library gaits: rungs - 1 blends between them are
#: walked ``hold`` steps each on the way (1: none, the gaits alone)
RUNGS = 2
#: m/s: a library gait's speed this close to another's is the same speed (one gait per speed)
SPEED_TOL = 1e-6


class SpeedCommandError(ValueError):
    """A speed command that cannot be read or walked (the message names the item)."""


@dataclass(frozen=True)
class SpeedCommand:
    """Piecewise-constant commanded speed: ``changes[i] = (t_i, v_i)``, t_0 = 0 (s, m/s)."""

    changes: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        if not self.changes or self.changes[0][0] != 0.0:
            raise SpeedCommandError("speed command: must start with a speed at t = 0")
        for (ta, _), (tb, _) in zip(self.changes, self.changes[1:]):
            if not tb > ta:
                raise SpeedCommandError(f"speed command: change times must increase, got {tb:g} s after {ta:g} s")
        for t, v in self.changes:
            if not (math.isfinite(v) and v > 0.0):
                raise SpeedCommandError(f"speed command: speed at t = {t:g} s must be a number > 0 m/s, got {v!r}")

    def at(self, t: float) -> float:
        """m/s commanded at time t (s)."""
        v = self.changes[0][1]
        for tc, vc in self.changes:
            if t >= tc - 1e-12:
                v = vc
        return v

    def to_text(self) -> str:
        return ",".join(f"{v:g}" if t == 0.0 else f"{v:g}@{t:g}" for t, v in self.changes)


def parse_speed_command(spec: str) -> SpeedCommand:
    """``"0.4,0.8@5,0.5@10"``: a speed (m/s), then changes speed@time (s); :class:`SpeedCommandError` naming
    the item that is not one."""
    items = [s.strip() for s in str(spec).split(",")]
    changes = []
    for i, item in enumerate(items):
        v_txt, at, t_txt = item.partition("@")
        if i == 0 and at:
            raise SpeedCommandError(f"--speed: the first item is the starting speed (m/s, no @time), got {item!r}")
        if i > 0 and not at:
            raise SpeedCommandError(f"--speed: after the first speed each item is speed@time (m/s@s), got {item!r}")
        try:
            v = float(v_txt)
            t = float(t_txt) if at else 0.0
        except ValueError:
            raise SpeedCommandError(f"--speed: {item!r} is not a speed{'@time' if i else ''} "
                                    f"(e.g. 0.4,0.8@5,0.5@10)") from None
        if not math.isfinite(t) or (at and t <= 0.0):
            raise SpeedCommandError(f"--speed: the time of {item!r} must be a number > 0 s")
        changes.append((t, v))
    return SpeedCommand(tuple(changes))


def library_dir(mechanism: str) -> Path:
    """``gaits/library/<mechanism>/`` (installed with the package)."""
    return gaits_dir() / "library" / mechanism


def library_gaits(mechanism: str, folder: str | Path | None = None) -> list[Gait]:
    """The mechanism's gaits over speed, sorted by speed: the committed gait and every file of
    ``folder`` (default :func:`library_dir`); each validated on load (a bad file's error names its
    field), each of ``mechanism``, no two of one speed."""
    folder = Path(folder) if folder is not None else library_dir(mechanism)
    gaits = [read_gait(committed_gait(mechanism))]
    files = sorted(folder.glob("*.json")) if folder.is_dir() else []
    for f in files:
        g = read_gait(f)
        if g.mechanism != mechanism:
            raise SpeedCommandError(f"{f}: mechanism: a {g.mechanism} gait in the {mechanism} library")
        gaits.append(g)
    gaits.sort(key=lambda g: g.velocity)
    for a, b in zip(gaits, gaits[1:]):
        if b.velocity - a.velocity < SPEED_TOL:
            raise SpeedCommandError(f"{mechanism} gait library: two gaits at {a.velocity:.3f} m/s")
    if len(gaits) < 2:
        raise SpeedCommandError(f"{mechanism}: no gait library in {folder} (sh scripts/make_library.sh builds it)")
    return gaits


class SpeedSchedule:
    """The library's references and the switch at touch-downs. Give :attr:`reference` to the
    controller, call :meth:`after_tick` after each tick's torque is out."""

    def __init__(self, bm: BipedModel, gaits: list[Gait], command: SpeedCommand, hold: int = HOLD_STEPS,
                 rungs: int = RUNGS):
        for name, n in (("hold", hold), ("rungs", rungs)):
            if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                raise SpeedCommandError(f"{name}: a whole number >= 1, got {n!r}")
        self.bm, self.command, self.hold = bm, command, hold
        self._since = hold  # sections since the last switch (the first may switch at once)
        self.speeds = [float(g.velocity) for g in gaits]
        lo, hi = self.speeds[0], self.speeds[-1]
        for t, v in command.changes:
            if not lo - 0.05 <= v <= hi + 0.05:
                raise SpeedCommandError(f"--speed: {v:g} m/s (t = {t:g} s) is outside the {bm.name} gait library's "
                                        f"{lo:.2f} to {hi:.2f} m/s")
        self.gaits = gaits
        lib = [GaitReference(bm, g) for g in gaits]
        # the ladder: each library gait, and between neighbours rungs - 1 blends passed through
        self.refs, self.ladder_speeds, self.library_rung = [], [], []
        for j, ref in enumerate(lib):
            if j:
                for r in range(1, rungs):
                    w = r / rungs
                    self.refs.append(blend(lib[j - 1], ref, w))
                    self.ladder_speeds.append((1 - w) * self.speeds[j - 1] + w * self.speeds[j])
            self.library_rung.append(len(self.refs))
            self.refs.append(ref)
            self.ladder_speeds.append(self.speeds[j])
        self.k_sec = section_phase(bm)
        self.i = self.nearest(command.at(0.0))
        self.ix = bm.idx("base_x")
        self._last: tuple[int, int] | None = None
        self._mark: tuple[float, float, float, float] | None = None  # t, hip x, commanded, gait speed at a section
        self.steps: list[dict] = []  # per section-to-section interval
        self.switches: list[dict] = []

    def nearest(self, v: float) -> int:
        """The ladder's rung of the library gait nearest to v (m/s)."""
        return self.library_rung[int(np.argmin([abs(s - v) for s in self.speeds]))]

    @property
    def speed(self) -> float:
        """m/s, the speed of the rung tracked now."""
        return self.ladder_speeds[self.i]

    @property
    def gait(self) -> Gait:
        """The library gait nearest to the rung tracked now (at the start: the first commanded speed's)."""
        return self.gaits[int(np.argmin([abs(s - self.speed) for s in self.speeds]))]

    @property
    def reference(self) -> GaitReference:
        return self.refs[self.i]

    @property
    def max_period(self) -> float:
        return max(g.period for g in self.gaits)

    def after_tick(self, t: float, q: np.ndarray, ctrl) -> None:
        """After the tick at t (s) with the measured q (physical): at a new section, the step's
        figures and the switch towards the commanded speed."""
        tr = ctrl.tracker
        key = (tr.step, tr.k)
        if key != self._last and tr.k == self.k_sec:
            self._section(t, float(q[self.ix]), ctrl)
        self._last = key

    def _section(self, t: float, x: float, ctrl) -> None:
        if self._mark is not None:
            t0, x0, cmd, v_gait = self._mark
            self.steps.append({"t": t0, "duration": t - t0, "commanded": cmd, "gait_speed": v_gait,
                               "achieved": (x - x0) / (t - t0) if t > t0 else None})
        cmd = self.command.at(t)
        target = self.nearest(cmd)
        self._since += 1
        if target != self.i and self._since >= self.hold:
            self._since = 0
            i = self.i + (1 if target > self.i else -1)
            self.switches.append({"t": t, "from": self.speed, "to": self.ladder_speeds[i]})
            self.i = i
            ctrl.use_reference(self.refs[i])
        self._mark = (t, x, cmd, self.speed)

    def record(self) -> dict:
        """The record's ``speed_command``: the command, the library's speeds, the switches, per step."""
        return {"command": self.command.to_text(), "library_speeds": self.speeds, "hold": self.hold,
                "ladder_speeds": self.ladder_speeds,
                "switches": self.switches, "steps": self.steps}


def blend(a: GaitReference, b: GaitReference, w: float) -> GaitReference:
    """The reference (1 - w) a + w b on normalized phase time (a transition rung between two
    library gaits, passed through for ``hold`` steps, never walked as a steady gait): per phase the
    duration blended, every column of a at tau T_a and of b at tau T_b, tau on b's samples."""
    t, tables = [], []
    for k in range(len(b.t)):
        ta, tb = a.t[k], b.t[k]
        da, db = a.duration[k], b.duration[k]
        tau = tb / db if db > 0 else np.zeros(len(tb))
        rows_a = np.column_stack([np.interp(tau * da, ta, col) for col in a.table[k].T]) if da > 0 \
            else np.repeat(a.table[k][:1], len(tb), axis=0)
        tables.append((1.0 - w) * rows_a + w * b.table[k])
        t.append(tau * ((1.0 - w) * da + w * db))
    return GaitReference.from_tables(b.bm, (a if w < 0.5 else b).gait, t, tables, b.rows, b.extrapolate)
