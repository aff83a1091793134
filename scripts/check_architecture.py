"""Check the package's architecture: imports point one way, no import cycle, modules of one job.

    python scripts/check_architecture.py          # exit 0 when every rule holds, 1 otherwise

Rules (docs/architecture.md):

1. **Layers.** Every module of the package belongs to a layer; a module may import modules of its
   own layer and of lower layers only:

       0 biped.robots            parameters, schedules, URDF export, variants, the package's data
         biped.gaits             (the committed gait files, package data)
       1 biped.dynamics          model, contact, phase dynamics, impacts, events, hybrid core,
                                 the replay simulator and the plant
       2 biped.control.formats   file formats (writer, reader, validator) and their checks
       3 biped.control.open_loop open-loop controllers of the replay (a gait's torques, the PD demo)
       4 biped.control.optimize | biped.control.track   (siblings: neither imports the other)
       5 biped.experiments       studies, Table 1, the robustness benches
       6 biped.viz               figures, views, report (they read files and results)
       7 biped.cli, biped        the command line and the public API

2. **No import cycle** among the package's modules (every import counts, also one inside a function).
3. **Module size.** No module of the package over 600 lines.

The import graph is read with :mod:`ast` from the source files (the package-dir mapping of
pyproject.toml), so nothing is imported or run.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# package -> source folder (pyproject.toml's [tool.setuptools.package-dir])
PACKAGES = {"biped": "biped", "biped.robots": "robots", "biped.dynamics": "dynamics", "biped.control": "control",
            "biped.experiments": "experiments", "biped.viz": "viz", "biped.gaits": "gaits"}
LAYERS = [
    ("biped.robots", "biped.gaits"),
    ("biped.dynamics",),
    ("biped.control.formats",),
    ("biped.control.open_loop",),
    ("biped.control.optimize", "biped.control.track"),
    ("biped.experiments",),
    ("biped.viz",),
    ("biped.cli", "biped"),
]
INDEPENDENT = [("biped.control.optimize", "biped.control.track")]
MAX_LINES = 600


def modules() -> dict[str, Path]:
    """Every module of the package: dotted name -> source file."""
    out: dict[str, Path] = {}
    for pkg, folder in PACKAGES.items():
        base = ROOT / folder
        for path in sorted(base.rglob("*.py")):
            rel = path.relative_to(base).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            name = ".".join([pkg, *parts])
            if pkg == "biped" and parts and parts[0] in ("robots", "dynamics", "control", "experiments", "viz", "gaits"):
                continue
            out[name] = path
    return out


def imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The package modules that module ``name`` imports (anywhere in its body)."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    found: set[str] = set()
    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def layer_of(name: str) -> tuple[int, str]:
    best = (-1, "")
    for i, group in enumerate(LAYERS):
        for prefix in group:
            if (name == prefix or name.startswith(prefix + ".")) and len(prefix) > len(best[1]):
                best = (i, prefix)
    return best


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def check() -> list[str]:
    mods = modules()
    known = set(mods)
    graph = {m: imports(m, p, known) for m, p in mods.items()}
    problems: list[str] = []
    for m, deps in sorted(graph.items()):
        lm, pm = layer_of(m)
        if lm < 0:
            problems.append(f"{m}: belongs to no layer")
            continue
        for d in sorted(deps):
            ld, pd = layer_of(d)
            if ld > lm:
                problems.append(f"{m} (layer {pm}) imports {d} (layer {pd}, higher)")
            for a, b in INDEPENDENT:
                if (pm, pd) in ((a, b), (b, a)):
                    problems.append(f"{m} imports {d}: {a} and {b} must not import each other")
    for comp in cycles(graph):
        problems.append("import cycle: " + " -> ".join(comp))
    for m, p in sorted(mods.items()):
        n = len(p.read_text().splitlines())
        if n > MAX_LINES:
            problems.append(f"{p.relative_to(ROOT)}: {n} lines (at most {MAX_LINES})")
    return problems


def main() -> int:
    problems = check()
    for p in problems:
        print(p)
    n = len(modules())
    print(f"check_architecture: {n} modules, {len(problems)} problem(s)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
