"""Row bookkeeping of the gait NLP: Jacobian blocks, named row blocks and the families that add them.

The constraint vector is assembled from **row families** (shooting defects, node path rows,
events, periodicity, ...). A family appends **row blocks** to a :class:`RowAssembler`: each
:class:`RowBlock` is a run of consecutive rows of one family at one phase (and node or segment),
with their names, bounds and the Jacobian :class:`Block` s that give their values. Everything
about a row (its family, phase, node, its bound) is recorded when it is added, never parsed back
from its name; the names (``nlp.row_names``) are for messages and tests.

The order in which blocks are added is the order of the constraint rows and of the Jacobian's
triplets (``jacobianstructure``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np


@dataclass
class Block:
    """Rows of the constraint vector that depend on a few variables only."""

    rows: np.ndarray  # row indices in the constraint vector
    cols: np.ndarray  # variable indices
    fn: Callable[[np.ndarray], np.ndarray]  # values of the rows from z[cols]
    linear: np.ndarray | None = None  # constant Jacobian (rows x cols) if the block is linear
    jac: Callable[[np.ndarray], np.ndarray] | None = None  # analytic Jacobian (rows x cols), if any

    def values(self, z: np.ndarray) -> np.ndarray:
        """The block's contribution to its rows at the full variable vector z."""
        return self.fn(z[self.cols]) if self.linear is None else self.linear @ z[self.cols]


@dataclass
class RowBlock:
    """Consecutive rows of one family at one phase (and node or segment): the unit of row bookkeeping."""

    family: str  # e.g. "defect", "path", "event", "periodic" (see the families' ``family``)
    phase: str | None  # the phase's name (None: a row of the whole step, e.g. periodicity)
    node: int | None  # node (path rows) or segment (defects) index in the phase; None: per phase or step
    names: list[str]  # the rows' names, as in ``nlp.row_names``
    rows: np.ndarray  # their indices in the constraint vector
    lower: np.ndarray  # their lower bounds (mixed units: m, N, N s, rad, m/s ...)
    upper: np.ndarray  # their upper bounds
    parts: list[Block] = field(default_factory=list)  # the Jacobian blocks adding to these rows

    def values(self, z: np.ndarray) -> np.ndarray:
        """The rows' values at the full variable vector z (the sum of their blocks' contributions)."""
        out = np.zeros(len(self.rows))
        r0 = self.rows[0] if len(self.rows) else 0
        for b in self.parts:
            out[b.rows - r0] += b.values(z)
        return out

    def row(self, name: str) -> int:
        """The constraint-vector index of the row called ``name`` in this block."""
        return int(self.rows[self.names.index(name)])


class RowAssembler:
    """Collects row blocks in order: the constraint vector's rows, bounds, names and Jacobian blocks."""

    def __init__(self) -> None:
        self.blocks: list[Block] = []  # Jacobian blocks, in triplet order
        self.row_blocks: list[RowBlock] = []
        self.cl: list[float] = []
        self.cu: list[float] = []
        self.row_names: list[str] = []

    @property
    def m(self) -> int:
        return len(self.cl)

    def add(self, family: str, names: list[str], cols, fn, lo, hi, linear=None, jac=None,
            phase: str | None = None, node: int | None = None) -> RowBlock:
        """Append rows ``names`` of ``family`` with values fn(z[cols]) (or linear @ z[cols]) within
        [lo, hi] (scalars or one per row) as a new row block."""
        r0 = len(self.cl)
        rows = np.arange(r0, r0 + len(names))
        block = Block(rows, np.asarray(cols, dtype=int), fn, linear, jac)
        self.blocks.append(block)
        lo_rows = np.broadcast_to(lo, len(names)).tolist()
        hi_rows = np.broadcast_to(hi, len(names)).tolist()
        self.cl.extend(lo_rows)
        self.cu.extend(hi_rows)
        self.row_names.extend(names)
        rb = RowBlock(family, phase, node, list(names), rows, np.asarray(lo_rows, dtype=float),
                      np.asarray(hi_rows, dtype=float), [block])
        self.row_blocks.append(rb)
        return rb

    def attach(self, rb: RowBlock, rows: np.ndarray, cols, linear: np.ndarray) -> Block:
        """Add a linear term linear @ z[cols] to the rows ``rows`` (a subset of ``rb``'s rows)."""
        block = Block(rows, cols, lambda zz: zz, linear)
        self.blocks.append(block)
        rb.parts.append(block)
        return block

    def values(self, z: np.ndarray) -> np.ndarray:
        """The collected rows' values at the full variable vector z."""
        c = np.zeros(self.m)
        for b in self.blocks:
            c[b.rows] += b.values(z)
        return c


class RowFamily:
    """A family of rows of the gait NLP (Pink-style: a small class per kind of constraint).

    Subclasses set ``family`` (the name their row blocks carry) and implement ``build``: per
    phase ``build(asm, p)``, per node ``build(asm, p, i)`` or per step ``build(asm)``, appending
    their row blocks to ``asm``. They read the NLP they belong to (its layout, options, dynamics)."""

    family: str = ""

    def __init__(self, nlp) -> None:
        self.nlp = nlp

    def add(self, asm: RowAssembler, names, cols, fn, lo, hi, phase: str | None = None,
            node: int | None = None, **kw) -> RowBlock:
        return asm.add(self.family, names, cols, fn, lo, hi, phase=phase, node=node, **kw)
