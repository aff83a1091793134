"""Type-check the package with mypy: ``python scripts/typecheck.py`` (exit code: mypy's).

The package's folders are mapped onto ``biped.*`` by setuptools (``pyproject.toml``'s package-dir),
which mypy does not read: this lays them out as the installed package would be (symbolic links in a
temporary folder) and runs ``mypy -p biped`` there with the project's ``[tool.mypy]`` settings.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"robots": "robots", "dynamics": "dynamics", "control": "control", "experiments": "experiments",
           "viz": "viz", "gaits": "gaits", "cli": "biped/cli"}


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="biped-typecheck-") as tmp:
        pkg = Path(tmp) / "biped"
        pkg.mkdir()
        for f in (ROOT / "biped").glob("*.py"):
            (pkg / f.name).symlink_to(f)
        for name, folder in FOLDERS.items():
            (pkg / name).symlink_to(ROOT / folder, target_is_directory=True)
        cmd = [sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"), "-p", "biped"]
        return subprocess.call(cmd, cwd=tmp)


if __name__ == "__main__":
    sys.exit(main())
