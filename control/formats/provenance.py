"""Which software made a result: the versions a gait file records beside its solver settings.

An interior-point solve of a nonconvex gait NLP is deterministic for one build of its numerical
stack, but another build (a newer NumPy, SciPy, Pinocchio or Ipopt wheel) rounds differently, and
the iterates can part and end in a different local optimum. A gait file therefore records the
versions it was made with (``software``), so a reproduction that differs can be told from a bug.

    >>> v = software_versions()
    >>> sorted(v)[:3]
    ['cyipopt-wheels', 'numpy', 'pin']
"""

from __future__ import annotations

import platform
from importlib import metadata

#: the distributions whose arithmetic a gait solve depends on (registry names)
SOLVER_STACK = ("pin", "numpy", "scipy", "cyipopt-wheels", "proxsuite")


def software_versions(packages: tuple[str, ...] = SOLVER_STACK) -> dict[str, str]:
    """``{distribution: version}`` of each installed package in ``packages``, plus ``python``
    (``"not installed"`` for a package that is not)."""
    out = {}
    for name in packages:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    out["python"] = platform.python_version()
    return out
