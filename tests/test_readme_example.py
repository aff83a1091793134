"""The README's Python example runs and prints what the README says it prints."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.mark.slow
def test_the_readme_example_prints_what_the_readme_shows(tmp_path):
    text = README.read_text()
    code = re.search(r"## Python in ten lines\n\n```python\n(.*?)```", text, re.S).group(1)
    shown = re.search(r"prints \(.*?\)\n\n```\n(.*?)```", text, re.S).group(1)
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout == shown
    assert (tmp_path / "runs" / "kneed_walk.json").is_file()
