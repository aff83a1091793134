"""The package's own files, found from the installed package (never from the working directory).

- :func:`committed_gait` (``gaits/<mechanism>.json``, installed as the package ``biped.gaits``),
  :func:`committed` (any committed gait file by its name under ``gaits/``, e.g. ``robust/kneed.json``)
  and :func:`gaits_dir`;
- :func:`urdf_path` (the committed URDF file) and :func:`urdf_record` (the repository-relative
  name a gait file records in its ``urdf`` field: the same string wherever the package lives);
- :func:`bench_dir`: the repository's ``bench/`` (the baseline's and the benches' committed
  results, not package data) when the package runs from a source checkout, else None.

A named file that is missing is a :class:`MissingInput` (a ``ValueError``: the command line's
one-line error, exit 2), never a silent fallback.
"""

from __future__ import annotations

from pathlib import Path

from biped.robots.generate import MECHANISMS
from biped.robots.generate import urdf_path as _urdf_path


class MissingInput(ValueError):
    """A named input file or folder does not exist (the message names it and what to give instead)."""


def _check_mechanism(mechanism: str) -> None:
    if mechanism not in MECHANISMS:
        raise ValueError(f"unknown mechanism {mechanism!r}; choose one of {', '.join(MECHANISMS)}")


def gaits_dir() -> Path:
    """The folder of the committed gait files (the installed package ``biped.gaits``)."""
    import biped.gaits

    return Path(biped.gaits.__file__).resolve().parent


def committed(name: str | Path) -> Path:
    """The committed gait file ``gaits/<name>`` (e.g. ``kneed.json``, ``robust/kneed_steep.json``);
    :class:`MissingInput` when the package has no such file."""
    path = gaits_dir() / name
    if not path.is_file():
        raise MissingInput(f"no committed gait file gaits/{Path(name).as_posix()} (in {gaits_dir()})")
    return path


def committed_gait(mechanism: str) -> Path:
    """The committed optimal gait of ``mechanism`` for the default robot (``gaits/<mechanism>.json``)."""
    _check_mechanism(mechanism)
    return committed(f"{mechanism}.json")


def gait_label(path: str | Path) -> str:
    """``gaits/<name>`` for a committed gait file (the name it has in the repository, the same
    wherever the package is installed), else the path as given."""
    try:
        rel = Path(path).resolve().relative_to(gaits_dir())
    except ValueError:
        return str(path)
    return f"gaits/{rel.as_posix()}"


def urdf_path(mechanism: str) -> Path:
    """The committed URDF file of ``mechanism`` (default parameters), in the installed package."""
    return _urdf_path(mechanism)


def urdf_record(mechanism: str) -> str:
    """The ``urdf`` field of a gait file of ``mechanism``: its URDF's path relative to the repository
    root (``robots/urdf/<mechanism>.urdf``), not where this installation keeps it."""
    _check_mechanism(mechanism)
    return f"robots/urdf/{mechanism}.urdf"


def repository_root() -> Path | None:
    """The source checkout the package runs from (an editable install), or None (an installed wheel)."""
    root = Path(__file__).resolve().parents[1]
    return root if (root / "pyproject.toml").is_file() and (root / "gaits").is_dir() else None


def bench_dir() -> Path | None:
    """The repository's ``bench/`` folder (committed bench results: the baseline's progress files,
    the robustness grids), or None when the package does not run from a source checkout."""
    root = repository_root()
    return root / "bench" if root is not None and (root / "bench").is_dir() else None


def committed_gaits() -> list[Path]:
    """Every committed gait file of the mechanisms' optima and robust variants: ``gaits/*.json``,
    then ``gaits/robust/*.json`` (each sorted by name; the seeds are left out)."""
    d = gaits_dir()
    return sorted(d.glob("*.json")) + sorted((d / "robust").glob("*.json"))
