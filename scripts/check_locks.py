"""Check every gait file's locked-joint forces against its schedule's declared locks.

A stop only pushes (force >= 0, see docs/modelling.md, "Locks"), a latch holds within its capacity;
on every sample of every file (:func:`biped.control.formats.gait_check.lock_violations`).
Prints one line per violation (file, phase, joint, force, bound) and each file's lock-force range,
and exits 1 if any file violates, 2 on a bad argument.

Run:  python scripts/check_locks.py [FILE ...]   (default: gaits/*.json gaits/robust/*.json gaits/seeds/*.json)
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str]) -> int:
    from biped.control.formats.gait import GaitFileError, read_gait
    from biped.control.formats.gait_check import lock_forces, lock_violations
    from biped.dynamics.model import load_model

    files = [Path(a) for a in argv] or sorted([*ROOT.glob("gaits/*.json"), *ROOT.glob("gaits/robust/*.json"),
                                              *ROOT.glob("gaits/seeds/*.json")])
    bad = 0
    for f in files:
        try:
            gait = read_gait(f)
        except (OSError, GaitFileError, ValueError) as exc:
            print(f"check_locks: {f}: {exc}", file=sys.stderr)
            return 2
        bm = load_model(gait.mechanism)
        name = f.relative_to(ROOT) if f.is_absolute() and ROOT in f.parents else f
        forces = lock_forces(bm, gait)
        ranges = ", ".join(f"{p}:{j} [{v.min():+.3f}, {v.max():+.3f}]" for (p, j), v in forces.items())
        viol = lock_violations(bm, gait)
        print(f"{name}: {'VIOLATES' if viol else 'ok'}" + (f"  ({ranges})" if ranges else "  (no locks)"))
        for v in viol:
            print(f"  {name}: {v.message()}")
        bad += bool(viol)
    print(f"{bad} of {len(files)} files violate their declared locks")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
