"""The progress line of the long runs (one implementation for the ``biped`` commands and the benches).

    progress = Progress("track kneed", total=20, unit="steps")
    say = progress.watch(print)       # a progress callback: prints each line, and feeds the meter
    run_tracking(..., progress=say)

A :class:`Progress` prints ``[progress] WHAT: STAGE, DONE/TOTAL UNIT (P %), M:SS elapsed, ETA M:SS``
on stderr, at most once per ``interval`` seconds (the first update, a new stage and the last one
always), never on stdout (which carries the command's own lines, or its ``--json``). It is on
when stderr is a terminal; ``BIPED_PROGRESS=1`` (or ``on=True``, ``biped ... --progress``) forces
it on, ``BIPED_PROGRESS=0`` (``--quiet``) off. The ETA is the remaining count at the rate of this
run (what a resumed run found done is not counted as its speed); without a total (an IPOPT stage)
the line has the count and the elapsed time only.

:meth:`Progress.watch` reads the progress lines the library already writes (their formats are
fixed here, and the CLI tests run them): ``N grid points, K already ...`` and ``N walks, K already
...`` (the first line of a study, of a bench), ``[n/N] ...`` (a study point, a bench walk),
``... stage k/n 'name' ...`` and ``  iter N ...`` (the staged gait NLP, ``biped optimize``),
``... refining with N substeps`` (its integrator refinement), ``step K done ...`` (a tracked
step), ``step K t=...`` (an event of the replay's step K, ``biped simulate``), ``run R: ...`` and
``  run R  eval E ...`` (the paper's method, ``biped baseline``), ``  running: ...; K/N finished``
(a study's heartbeat while no point finishes), ``open loop: ...``, ``closed
loop: ...``, ``step-to-step: ...`` (the maps of ``biped stability``: the stage only).
"""

from __future__ import annotations

import os
import re
import sys
import time
from collections.abc import Callable

ENV = "BIPED_PROGRESS"

_BANNER = re.compile(r"(\d+) (?:grid points|walks), (\d+) already")
_COUNT = re.compile(r"^\[(\d+)/(\d+)\]")
_STAGE = re.compile(r"stage (\d+)/(\d+) '([\w-]+)'")
_ITER = re.compile(r"^\s*iter\s+(\d+)\s")
_REFINE = re.compile(r"refining with (\d+) substeps")
_STEP = re.compile(r"^\s*(?:step (\d+)|partial first step) done")
_SIM_EVENT = re.compile(r"^\s*step (\d+) t=")
_LOOP = re.compile(r"^\s*(open loop|closed loop|step-to-step): ")
_RUN = re.compile(r"^run (\d+):")
_EVAL = re.compile(r"^\s*run (\d+)\s+eval\s+(\d+)")
_RUNNING = re.compile(r"^\s*running: .*?; (\d+)/(\d+) finished")


def enabled(on: bool | None = None, stream=None) -> bool:
    """Whether a progress line is printed: ``on`` if given, else ``BIPED_PROGRESS`` (1/0), else
    whether ``stream`` (default stderr) is a terminal."""
    if on is not None:
        return on
    env = os.environ.get(ENV, "").strip().lower()
    if env in ("1", "on", "yes", "always"):
        return True
    if env in ("0", "off", "no", "never"):
        return False
    isatty = getattr(stream or sys.stderr, "isatty", None)
    return bool(isatty and isatty())


def clock(seconds: float) -> str:
    """``M:SS`` or ``H:MM:SS``."""
    s = int(round(max(seconds, 0.0)))
    h, m = divmod(s, 3600)
    m, s = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """The progress line of one run (see the module)."""

    def __init__(self, what: str, total: int | None = None, unit: str = "", *, on: bool | None = None,
                 stream=None, interval: float = 1.0, now: Callable[[], float] = time.monotonic):
        self.what, self.total, self.unit = what, total, unit
        self.stream = stream
        self.on = enabled(on, stream)
        self.interval, self.now = interval, now
        self.t0 = now()
        self.done: int | None = None
        self.done0 = 0  # the count this run started from (a resumed study's or bench's: their first line says)
        self.stage: str | None = None
        self.note: str | None = None
        self._last: float | None = None
        self.printed: list[str] = []  # every line printed (for a caller's summary; the tests)

    def line(self) -> str:
        parts = [p for p in (self.stage, self.note) if p]
        elapsed = self.now() - self.t0
        if self.done is not None and self.total:
            count = f"{self.done}/{self.total}" + (f" {self.unit}" if self.unit else "")
            parts.append(f"{count} ({100 * self.done / self.total:.0f} %)")
        elif self.done is not None:
            parts.append(f"{self.unit} {self.done}" if self.unit else str(self.done))
        parts.append(f"{clock(elapsed)} elapsed")
        eta = self.eta(elapsed)
        if eta is not None:
            parts.append(f"ETA {clock(eta)}")
        return f"[progress] {self.what}: " + ", ".join(parts)

    def eta(self, elapsed: float) -> float | None:
        """Seconds left at this run's rate, or None (no total, nothing done yet)."""
        if not self.total or self.done is None or self.done <= self.done0:
            return None
        return max(self.total - self.done, 0) * elapsed / (self.done - self.done0)

    def update(self, done: int | None = None, total: int | None = None, stage: str | None = None,
               note: str | None = None) -> None:
        """A new count (and total, stage, note); prints the line when it is due."""
        new_stage = stage is not None and stage != self.stage
        if stage is not None:
            self.stage = stage
        if total is not None:
            self.total = total
        if note is not None:
            self.note = note
        if new_stage:  # a stage counts from 0, from its own start
            self.done0, self.t0 = 0, self.now()
        if done is not None:
            self.done = done
        if not self.on:
            return
        t = self.now()
        last = self.total is not None and self.done is not None and self.done >= self.total
        if self._last is None or new_stage or last or t - self._last >= self.interval:
            self._last = t
            text = self.line()
            self.printed.append(text)
            print(text, file=self.stream or sys.stderr, flush=True)

    def watch(self, say: Callable[[str], None] | None) -> Callable[[str], None]:
        """A progress callback: each line to ``say`` (None: dropped), and the count it carries
        (the formats of the module's docstring) to this meter."""
        if not self.on:
            return say or (lambda s: None)

        def feed(s: str) -> None:
            if say is not None:
                say(s)
            self.read(s)

        return feed

    def read(self, s: str) -> None:
        """Update from one of the library's progress lines (other lines are ignored)."""
        if m := _BANNER.search(s):  # a study's or bench's first line: the total, and what is done before
            self.total, self.done0 = int(m[1]), int(m[2])
            self.update(int(m[2]))
        elif m := _COUNT.match(s):
            self.update(int(m[1]), int(m[2]))
        elif m := _STAGE.search(s):
            self.total = None
            self.update(0, stage=f"stage {m[1]}/{m[2]} '{m[3]}'")
        elif m := _ITER.match(s):
            self.update(int(m[1]))
        elif m := _REFINE.search(s):
            self.update(0, stage=f"refining with {m[1]} substeps")
        elif (m := _STEP.match(s)) and m[1]:  # a partial first step (a walk from mid-step) is not counted
            self.update(int(m[1]))
        elif m := _SIM_EVENT.match(s):  # an event of the replay's step K: K steps are done
            self.update(int(m[1]))
        elif m := _LOOP.match(s):
            self.update(stage=m[1])
        elif m := _RUN.match(s):
            self.update(int(m[1]), note="")
        elif m := _RUNNING.match(s):  # a study's heartbeat while its points run: the line, due or not
            self.update(int(m[1]), int(m[2]))
        elif m := _EVAL.match(s):
            self.update(note=f"run {m[1]} eval {m[2]}")
