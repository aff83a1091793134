"""The whole-body controller in a process of its own, fed through shared memory, as on a robot.

On a robot the control loop owns a core: it reads the sensors, computes, writes the motor
command, and nothing else runs there. In simulation the plant (RK4 at 0.1 ms, Python) runs
between two ticks in the same thread and evicts the controller's working set from the core's
caches; the controller's next tick then pays for it (bench/bench_track.py measures both).
:class:`ControllerProcess` runs :class:`biped.control.track.wbc.WholeBodyController` in a child
process (its own core on this 2-core machine) and exchanges one tick's data through a
``multiprocessing.shared_memory`` block:

    parent: write t, q, v, sensor bits -> bump ``seq_in`` -> wait for ``seq_out == seq_in``
    child:  wait for a new ``seq_in`` -> compute (timed) -> write torque and tick info -> ``seq_out``

Both sides spin on the sequence counters (yielding the CPU every few thousand polls), so a
tick's round trip adds a few microseconds, not a scheduler wake-up. The child's timing of
``compute`` (state read -> torque written, Python included) is the per-tick compute;
:attr:`ControllerProcess.last_roundtrip_us` is the parent's view including the exchange. The
exchange relies on x86's store ordering (the payload is written before the counter), which
CPython's single-threaded writes preserve on that architecture.

The interface is the controller's: ``compute(t, q, v, contacts, latched)`` returns the torque
(N m, physical names) and sets ``info`` (a :class:`biped.control.track.wbc.TickInfo`); ``close()``
stops the child and fetches its failure counts and phase switches. A child that dies or stops
answering raises :class:`ControllerProcessError` in the parent instead of hanging.
"""

from __future__ import annotations

import os
import pickle
import select
import signal
import subprocess
import sys
import time
from multiprocessing import resource_tracker, shared_memory

import numpy as np

from biped.control.formats.gait import Gait
from biped.control.track.mass_schedule import tracking_references
from biped.control.track.wbc import STATUSES, TickInfo, WBCGains, WholeBodyController
from biped.dynamics.model import load_model
from biped.robots.params import RobotParams

_SPIN_YIELD = 4096  # polls between two os.sched_yield() calls while waiting
_STOP = -1.0


class ControllerProcessError(RuntimeError):
    """The controller process died, failed or did not answer in time."""


class _Layout:
    """Offsets of the shared float64 block (counts and codes are stored exactly as floats)."""

    def __init__(self, nv: int, n_toes: int, n_joints: int, n_forces: int):
        self.nv, self.n_toes, self.n_joints, self.n_forces = nv, n_toes, n_joints, n_forces
        o = 0

        def take(n: int) -> slice:
            nonlocal o
            s = slice(o, o + n)
            o += n
            return s

        self.seq_in, self.seq_out = take(1).start, take(1).start
        self.t = take(1).start
        self.q, self.v = take(nv), take(nv)
        self.contacts, self.latched = take(n_toes), take(n_joints)
        self.tau = take(nv)
        # k, step, ok, status, update_us, solve_us, iterations, margins, tick_us, n_forces, mass_scale
        self.scalars = take(11)
        self.q_ref = take(nv)
        self.forces = take(n_forces)
        self.size = o


def _send(out, kind: str, payload) -> None:
    pickle.dump((kind, payload), out)
    out.flush()


def _child_main() -> None:
    """The controller loop of the child process: its configuration comes pickled on stdin,
    its messages ("ready", "done", "error") go pickled to stdout."""
    out = sys.stdout.buffer
    sys.stdout = sys.stderr  # nothing else may write to the message pipe
    # Ctrl-C at a terminal reaches the whole process group: the parent alone handles it (it kills
    # this process and frees the block); SIGTERM ends this process quietly
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda *_: os._exit(0))
    parent = os.getppid()
    try:
        name, layout, gait, params, gains, control_dt, start_phase, t0, cpu = pickle.load(sys.stdin.buffer)
        shm = shared_memory.SharedMemory(name=name)
    except Exception as exc:
        try:
            _send(out, "error", f"{type(exc).__name__}: {exc}")
        except OSError:  # the parent is gone (interrupted while it sent the configuration)
            pass
        return
    if cpu is not None:  # pinned, as a robot's control loop is
        os.sched_setaffinity(0, {cpu})
    # the parent owns the block: without this the child's resource tracker would unlink it at exit
    resource_tracker.unregister(shm._name, "shared_memory")
    try:
        buf = np.ndarray((layout.size,), dtype=np.float64, buffer=shm.buf)
        bm = load_model(gait.mechanism, params)
        ref, schedule = tracking_references(bm, gait, gains.mass_rate)  # a multi-mass file's members, with the estimate
        ctrl = WholeBodyController(bm, ref, gains, t0=t0, control_dt=control_dt, start_phase=start_phase,
                                   schedule=schedule)
        toes, joints = list(bm.toe_frame), list(bm.joint_names)
        status_code = {s: i for i, s in enumerate(STATUSES)}
        L = layout
        last = buf[L.seq_in]
        _send(out, "ready", None)
        while True:
            polls = 0
            while buf[L.seq_in] == last:
                polls += 1
                if polls == _SPIN_YIELD:
                    polls = 0
                    os.sched_yield()
                    if os.getppid() != parent:  # the parent died (killed): no orphan spinning on
                        return
            seq = buf[L.seq_in]
            last = seq
            if seq == _STOP:
                break
            t0 = time.perf_counter()
            t = float(buf[L.t])
            q, v = buf[L.q].copy(), buf[L.v].copy()
            cbits, lbits = buf[L.contacts], buf[L.latched]
            contacts = frozenset(x for x, on in zip(toes, cbits) if on)
            latched = frozenset(x for x, on in zip(joints, lbits) if on)
            tau = ctrl.compute(t, q, v, contacts, latched)
            buf[L.tau] = tau
            t1 = time.perf_counter()
            info = ctrl.info
            nf = len(info.forces)
            buf[L.scalars] = (info.k, info.step, info.ok, status_code[info.status], info.update_us, info.solve_us,
                              info.iterations, info.margins, (t1 - t0) * 1e6, nf, info.mass_scale)
            buf[L.q_ref] = info.q_ref
            buf[L.forces.start: L.forces.start + nf] = info.forces
            buf[L.seq_out] = seq
            ctrl.after_tick()  # the torque is out: the estimator's work, while the parent steps the plant
        _send(out, "done", {"failures": ctrl.failures, "statuses": dict(ctrl.statuses),
                            "transitions": list(ctrl.tracker.transitions),
                            "mass_scale": ctrl.mass_scale})
    except Exception as exc:  # report it: the parent raises ControllerProcessError, never hangs
        try:
            _send(out, "error", f"{type(exc).__name__}: {exc}")
        except OSError:  # the parent is gone
            pass
    finally:
        shm.close()


class ControllerProcess:
    """:class:`WholeBodyController` for ``gait`` running in a child process (see the module doc).

    ``cpu``: pin the child to this core (``os.sched_setaffinity``); None leaves it to the scheduler.
    ``start_phase``, ``t0``: the phase the controller starts in and its start time (s).
    """

    def __init__(self, gait: Gait, params: RobotParams | None = None, gains: WBCGains | None = None,
                 control_dt: float = 1e-3, timeout: float = 60.0, start_phase: int = 0, t0: float = 0.0,
                 cpu: int | None = None):
        if cpu is not None and cpu not in os.sched_getaffinity(0):
            raise ValueError(f"cpu {cpu} is not one this process may run on: {sorted(os.sched_getaffinity(0))}")
        bm = load_model(gait.mechanism, params)
        self.toes, self.joints = list(bm.toe_frame), list(bm.joint_names)
        n_forces = max(ph.constraints.rows + len(bm.springs) for ph in bm.mechanism.phases)
        self.layout = L = _Layout(bm.nv, len(self.toes), len(self.joints), n_forces)
        self.timeout = float(timeout)  # s without an answer before the parent gives up
        self._shm = shared_memory.SharedMemory(create=True, size=8 * L.size)
        self._proc = None
        self._closed = False
        try:  # an interrupt from here on kills the child and frees the block (no orphan, no leaked segment)
            self._start(L, gait, params, gains, control_dt, start_phase, t0, cpu)
        except BaseException:
            self._kill()
            raise

    def _start(self, L, gait, params, gains, control_dt, start_phase, t0, cpu) -> None:
        self._buf = np.ndarray((L.size,), dtype=np.float64, buffer=self._shm.buf)
        self._buf[:] = 0.0
        # a fresh interpreter running this module (not multiprocessing's spawn: that re-imports the
        # caller's __main__, which a user's script need not guard)
        self._proc = subprocess.Popen([sys.executable, "-m", __name__], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE)
        pickle.dump((self._shm.name, L, gait, params, gains or WBCGains(), control_dt, start_phase, t0, cpu),
                    self._proc.stdin)
        self._proc.stdin.close()
        self._seq = 0.0
        self.info: TickInfo | None = None
        self.last_tick_us = float("nan")  # compute time measured in the child, us
        self.last_roundtrip_us = float("nan")  # the parent's wait for the torque, us
        self.failures, self.statuses, self.transitions = 0, {}, []
        self.mass_scale = 1.0  # the child controller's mass-scale estimate, fetched at close
        self._closed = False
        self._expect("ready")

    def _alive(self) -> bool:
        return self._proc.poll() is None

    def _expect(self, what: str):
        """The child's next message, which must be ``what`` (its payload)."""
        fd = self._proc.stdout
        deadline = time.monotonic() + self.timeout
        while True:
            ready, _, _ = select.select([fd], [], [], 0.1)
            if ready:
                break
            if not self._alive():
                self._abort(f"the controller process exited (code {self._proc.returncode}) before {what!r}")
            if time.monotonic() > deadline:
                self._abort(f"no {what!r} from the controller process within {self.timeout} s")
        try:
            kind, payload = pickle.load(fd)
        except EOFError:
            self._abort(f"the controller process closed its pipe before {what!r}")
        if kind == "error":
            self._abort(f"the controller process failed: {payload}")
        if kind != what:
            self._abort(f"the controller process sent {kind!r}, expected {what!r}")
        return payload

    def _abort(self, msg: str):
        self._kill()
        raise ControllerProcessError(msg)

    def _kill(self) -> None:
        self._closed = True
        if self._proc is not None:
            if self._alive():
                self._proc.kill()
            self._proc.wait(5.0)
            for pipe in (self._proc.stdin, self._proc.stdout):
                try:
                    pipe.close()
                except OSError:
                    pass
        self._release()

    def abort(self) -> None:
        """Kill the child and free the shared block at once (an interrupted or failed run); a
        closed controller is left as it is."""
        if not self._closed:
            self._kill()

    def compute(self, t: float, q: np.ndarray, v: np.ndarray, contacts: frozenset[str],
                latched: frozenset[str]) -> np.ndarray:
        """Motor torques (N m, full length, physical names) for the measured state at time t (s)."""
        if self._closed:
            raise ControllerProcessError("the controller process is closed")
        L, buf = self.layout, self._buf
        t_in = time.perf_counter()
        buf[L.t] = t
        buf[L.q] = q
        buf[L.v] = v
        buf[L.contacts] = [x in contacts for x in self.toes]
        buf[L.latched] = [x in latched for x in self.joints]
        self._seq += 1.0
        seq = self._seq
        buf[L.seq_in] = seq
        polls = 0
        deadline = None
        while buf[L.seq_out] != seq:
            polls += 1
            if polls == _SPIN_YIELD:
                polls = 0
                os.sched_yield()
                now = time.perf_counter()
                deadline = deadline or now + self.timeout
                if not self._alive():
                    self._expect("an answer to tick %d" % int(seq))  # raises with the child's error, if it sent one
                if now > deadline:
                    self._abort(f"the controller process did not answer tick {int(seq)} within {self.timeout} s")
        self.last_roundtrip_us = (time.perf_counter() - t_in) * 1e6
        s = buf[L.scalars]
        k, step, ok, code, upd, solve, it, margins, tick_us, nf, mass = s
        self.last_tick_us = float(tick_us)
        self.info = TickInfo(int(k), int(step), bool(ok), STATUSES[int(code)], float(upd), float(solve), int(it),
                             buf[L.q_ref].copy(), buf[L.forces.start: L.forces.start + int(nf)].copy(), int(margins),
                             float(mass))
        return buf[L.tau].copy()

    def after_tick(self) -> None:
        """Nothing here: the child runs its controller's after-tick work once it has answered."""

    def __call__(self, meas) -> np.ndarray:
        """``compute`` on a :class:`biped.dynamics.plant.Measurement`."""
        return self.compute(meas.t, meas.q, meas.v, meas.contacts, meas.latched)

    def close(self) -> None:
        """Stop the child; fetch its failure count, fallback reasons and phase switches."""
        if self._closed:
            return
        self._buf[self.layout.seq_in] = _STOP
        out = self._expect("done")
        self.failures, self.statuses = int(out["failures"]), dict(out["statuses"])
        self.transitions = list(out["transitions"])
        self.mass_scale = float(out["mass_scale"])
        self._proc.wait(5.0)
        self._proc.stdout.close()
        self._closed = True
        self._release()

    def _release(self) -> None:
        try:
            self._shm.close()
            self._shm.unlink()
        except FileNotFoundError:
            pass

    def __enter__(self) -> ControllerProcess:
        return self

    def __exit__(self, *exc) -> None:
        if exc[0] is None:
            self.close()
        elif not self._closed:
            self._kill()


if __name__ == "__main__":
    _child_main()
