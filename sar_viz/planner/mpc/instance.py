"""One block's instance in a tick of the team MPC: its NLP, robots, parameters and result
(`BlockInstance`), filled by `TeamMPC` and read by its collaborators."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sar_viz.planner.mpc.block import BlockNLP
from sar_viz.planner.mpc.window import SlopeWindow

_FALLBACK_RANK = {None: 0, "shifted": 1, "stop": 2}


@dataclass
class BlockInstance:
    """One block's instance this tick: its NLP, robots, parameters and result."""

    nlp: BlockNLP
    """The NLP of the block's shape (lane 0's: every lane's has the same layout)."""
    robots: tuple[str, ...]
    """Its robots, bipeds first: the NLP's slots in order."""
    x0: dict[str, np.ndarray]
    """Measured state per robot."""
    wins: dict[str, SlopeWindow]
    """Terrain window per biped."""
    carrying: set[frozenset[str]]
    """The carrying pairs among its bipeds."""
    p: np.ndarray
    """NLP parameters."""
    ubg: np.ndarray
    """Upper row bounds (the band's upper bound switched on for carrying pairs)."""
    w: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """The plan: decision vector of the solver's iterate or of a fallback."""
    status: str = ""
    """Solver return status, or why the solver was not used."""
    ok: bool = False
    """The solver produced the plan."""
    fallback: str | None = None
    """None, `shifted` or `stop`."""
    iterations: int = 0
    """Solver iterations over every resume."""
    solve_ms: float = 0.0
    """Wall time spent on the block this tick [ms]."""

    def pairs(self) -> list[tuple[str, str]]:
        """The biped pairs whose band the block's NLP holds."""
        return [(self.robots[p.a], self.robots[p.b]) for p in self.nlp.pairs]


def severity(blk: BlockInstance) -> tuple[int, bool, bool]:
    """Orders blocks for `Plan.status`: worst fallback, then not ok, then not fully solved."""
    return (_FALLBACK_RANK[blk.fallback], not blk.ok, blk.status != "Solve_Succeeded")
