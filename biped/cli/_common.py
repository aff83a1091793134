"""Arguments shared by the subcommands."""

from __future__ import annotations

from biped.robots.generate import MECHANISMS


def add_params(p) -> None:
    p.add_argument("--params", default=None, metavar="FILE", help="robot parameter file (TOML; default TARMER)")


def add_mechanism(p, default: str | None = "kneed", help: str = "leg mechanism (default kneed)") -> None:
    p.add_argument("--mechanism", "-m", default=default, choices=MECHANISMS, help=help)


def add_common(p, mechanism: bool = True) -> None:
    """``--params FILE`` and (``mechanism``) ``--mechanism/-m NAME``."""
    add_params(p)
    if mechanism:
        add_mechanism(p)
