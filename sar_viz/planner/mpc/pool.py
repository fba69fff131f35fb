"""The team MPC's blocks solved on two cores.

A tick's blocks are independent problems (`sar_viz.planner.mpc.team`: the band rows between two
blocks can never be active), but CasADi holds the GIL through a solve, so threads would run them one
after
another. The blocks are dealt to two lanes (`BlockSolverPool.deal`); with `processes=2` a
helper *process* runs lane 1 with its own solvers, built from the same `BlockModels` and
options, while this process runs lane 0. With `processes=1` this process runs both lanes, one
after the other, with the same solvers per lane, so the plans are the same to the bit either
way (`tests/test_mpc_pool.py` checks whole missions).

What crosses the pipe per tick is numbers: each lane-1 block's start, parameters and bounds
out, its iterate back (a few kB). The helper is a fresh interpreter (`python -m
sar_viz.planner.mpc.pool FD`) in its own session that leaves signals to this process and ends when
the pipe closes, so it never outlives this process nor stops in the middle of a step.

The resume rule (`solve_block`) runs wherever the block is solved: a cold start that hits
`max_iter` is resumed from its iterate, a warm start only while its iterate is infeasible.
"""

from __future__ import annotations

import logging
import multiprocessing.connection
import os
import time
import weakref
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from sar_viz.helper_process import (
    HelperProcess,
    helper_connection,
    ignore_the_parents_signals,
    own_peak_rss_mb,
)
from sar_viz.planner.mpc import second_core
from sar_viz.planner.mpc.block import (
    FEASIBILITY_TOL,
    BlockModels,
    BlockNLP,
    block_solver,
    row_violation,
)

_log = logging.getLogger(__name__)

Shape = tuple[int, int]
"""A block shape: (n_bipeds, n_quads)."""

LANES = 2
"""The tick's blocks are always dealt to this many lanes, each with its own solver per shape,
whether one process runs them all or each lane has a process (see `BlockSolverPool`)."""
HELPER_TIMEOUT_S = 120.0
"""A helper that has not answered a tick's blocks after this long is stopped (its blocks are
solved here, and every later tick runs in this process)."""


@dataclass(frozen=True)
class SolveJob:
    """One block's solve this tick, as numbers: what `solve_block` needs besides the NLP."""

    shape: Shape
    w0: np.ndarray
    lam_x0: np.ndarray
    lam_g0: np.ndarray
    p: np.ndarray
    ubg: np.ndarray
    resumes: int
    """How often a solve that stopped at `max_iter` is resumed from its iterate."""
    keep_feasible: bool
    """Stop resuming at a feasible iterate (warm starts: it is kept as it is)."""
    rti: bool
    """Real-time iteration: a converged iterate ends the resumes."""


@dataclass(frozen=True)
class SolveOutcome:
    """What `solve_block` returns: the last iterate (None after a solver error)."""

    raw: SimpleNamespace | None
    iterations: int
    """Iterations over every resume."""
    error: str | None
    """`solver error: ...` when casadi raised (e.g. NaN evaluations); else None."""
    solve_ms: float
    """Wall time of the solves, in the process that ran them [ms]."""


def solve_block(nlp: BlockNLP, job: SolveJob) -> SolveOutcome:
    """Solve one block, resuming from the iterate as `job` says."""
    t0 = time.perf_counter()
    w0, lam_x0, lam_g0 = job.w0, job.lam_x0, job.lam_g0
    iters = 0
    raw: SimpleNamespace | None = None
    for _ in range(1 + job.resumes):
        try:
            raw = nlp.solve(w0, lam_x0, lam_g0, job.p, job.ubg)
        except RuntimeError as err:  # IPOPT can throw on NaN evaluations
            return SolveOutcome(None, iters, f"solver error: {err}", _ms_since(t0))
        iters += raw.iterations
        if not raw.at_max_iter or (job.rti and raw.converged):
            break
        if job.keep_feasible and row_violation(nlp, raw.g, job.ubg) <= FEASIBILITY_TOL:
            break  # a feasible warm iterate is kept as it is
        w0, lam_x0, lam_g0 = raw.w, raw.lam_x, raw.lam_g
    return SolveOutcome(raw, iters, None, _ms_since(t0))


def _ms_since(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity, else the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


class Processes(int):
    """A process count with the reason it was chosen (`bench` prints it)."""

    reason: str

    def __new__(cls, value: int, reason: str) -> Processes:
        chosen = super().__new__(cls, value)
        chosen.reason = reason
        return chosen


def default_processes() -> Processes:
    """What the commands that run one mission use (`--mpc-processes auto`): a process per
    lane where the cores for it are there, measured (`second_core.probe`), not only counted."""
    found = second_core.probe(min(LANES, usable_cores()))
    return Processes(min(LANES, found.processes), found.reason)


def parse_processes(text: str) -> Processes:
    """`--mpc-processes`: `auto` (`default_processes()`) or 1 to `LANES`."""
    if text.strip().lower() == "auto":
        return default_processes()
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"expected auto or 1 to {LANES}, got {text!r}") from None
    if not 1 <= value <= LANES:
        raise ValueError(f"expected auto or 1 to {LANES}, got {value}")
    return Processes(value, "as asked")


# ---------------------------------------------------------------------------------------------
# the helper process
# ---------------------------------------------------------------------------------------------


class BlockSolvers:
    """One lane's solvers: a `BlockNLP` per shape, built on first use from the models."""

    def __init__(self, models: BlockModels, solver: str, options: Mapping[str, object]):
        self._models, self._solver, self._options = models, solver, dict(options)
        self._nlps: dict[Shape, BlockNLP] = {}
        self.builds: Counter[Shape] = Counter()
        """How often each shape was built (once, and again after a `fresh` whose renewal it
        refused: `BlockNLP.renew`)."""

    def __call__(self, shape: Shape) -> BlockNLP:
        nlp = self._nlps.get(shape)
        if nlp is None:
            solver, options = block_solver(self._solver, self._options, shape[0],
                                           self._models.cfg)
            nlp = self._nlps[shape] = BlockNLP(*shape, self._models, solver, options)
            self.builds[shape] += 1
        return nlp

    @property
    def built(self) -> Mapping[Shape, BlockNLP]:
        """The NLPs built so far, by shape."""
        return self._nlps

    def fresh(self, shapes: Sequence[Shape] = ()) -> None:
        """Every solver in a fresh state, as if built anew (FATROP's state is dropped): each
        built one renewed (`BlockNLP.renew`), or dropped once it cannot be; `shapes` built now
        if they are not."""
        self._nlps = {shape: nlp for shape, nlp in self._nlps.items() if nlp.renew()}
        for shape in shapes:
            self(shape)


def _helper_main(conn: multiprocessing.connection.Connection) -> None:
    """The helper's loop: take the models, build the shapes, then solve what it is sent, in
    order, until told to stop (or until the pipe closes: the parent is gone)."""
    # the parent finishes the step it is in (this lane's half included, so an interrupted
    # run is a prefix of an uninterrupted one), then closes the pipe, which ends this loop
    ignore_the_parents_signals()
    try:
        models, solver, options, shapes = conn.recv()
        nlp_for = BlockSolvers(models, solver, options)
        nlp_for.fresh(shapes)
        while True:
            kind, payload = conn.recv()
            if kind == "stop":
                return
            if kind == "solve":
                conn.send(("solved", [solve_block(nlp_for(job.shape), job) for job in payload]))
            elif kind == "rebuild":  # a reset: fresh solvers (FATROP keeps state between solves)
                nlp_for.fresh(shapes)
            elif kind == "peak_rss":
                conn.send(("peak_rss", own_peak_rss_mb()))
    except (EOFError, OSError, KeyboardInterrupt):
        return


class BlockSolverPool:
    """The tick's blocks dealt to `LANES` lanes, run by this process and at most one helper.

    FATROP carries state from one solve to the next of the same solver (measured: one carrying
    pair's block took 10 or 14 iterations depending on which block that solver solved before),
    so a block's plan depends on what its solver solved earlier. Each lane therefore has its
    own solver per shape, and the deal is a function of the tick's blocks and of the previous
    tick's iteration counts (never of wall time): a lane sees the same sequence of problems
    whichever process runs it, and a mission's records are the same to the bit with one
    process or two, on any machine.

    `lane0` are this process's lane-0 solvers (the `TeamMPC`'s own, which also give every
    block its layout); lane 1's are built here or, with `processes=2`, in the helper from the
    same `models`, `solver` and `options`: `shapes` up front, the others on first use. A
    helper that cannot be started leaves its lane to this process (the same records); one
    that fails mid-mission too, but the lane's solvers then start afresh, so the mission goes
    on but no longer matches an uninterrupted run.
    """

    def __init__(self, lane0: BlockSolvers, models: BlockModels, solver: str,
                 options: Mapping[str, object], shapes: Sequence[Shape], processes: int):
        if not 1 <= processes <= LANES:
            raise ValueError(f"MPC processes must be 1 to {LANES}, got {processes}")
        self._lane0 = lane0
        self._lane1 = BlockSolvers(models, solver, options)
        """Lane 1's solvers when this process runs that lane."""
        self.processes = processes
        self._shapes = list(shapes)
        """Lane 1's shapes built up front (the rest on first use), here or in the helper."""
        self._helper = HelperProcess.start(
            "sar_viz.planner.mpc.pool", (models, solver, dict(options), tuple(shapes)),
            "MPC helper", _log) if processes > 1 else None
        if self._helper is None:  # this process runs lane 1: build its shapes now, not in a tick
            self._lane1.fresh(self._shapes)
        self._iterations: dict[Any, int] = {}
        """Iterations of each block key (its robots) last tick: the deal's cost estimate."""
        self._lane1_moved = False
        """Lane 1 was meant for the helper and runs here (said once)."""
        self._finalizer = weakref.finalize(self, _stop_helper, self._helper)

    @property
    def helpers_running(self) -> int:
        """1 while the helper runs lane 1, else 0."""
        return int(self._helper is not None and self._helper.alive)

    def helper_pid(self) -> int | None:
        """The helper's process id while it runs."""
        return self._helper.pid if self._helper is not None and self._helper.alive else None

    def helper_peak_rss_mb(self) -> float | None:
        """The helper's peak resident memory so far [MB] (None: no helper runs)."""
        if self._helper is None or not self._helper.alive:
            return None
        answer = self._helper.ask(("peak_rss", None), "peak_rss", HELPER_TIMEOUT_S)
        return None if answer is None else float(answer)

    def solve(self, keyed_jobs: Sequence[tuple[Any, SolveJob]]) -> list[SolveOutcome]:
        """Every job's outcome, in order; `key` names the block (its robots) for the deal."""
        lanes = self.deal(keyed_jobs)
        jobs = [job for _, job in keyed_jobs]
        outcomes: dict[int, SolveOutcome] = {}
        helper = self._helper if self._helper is not None and self._helper.alive else None
        if helper is not None and not (lanes[1] and helper.send(
                ("solve", [jobs[i] for i in lanes[1]]))):
            helper = None  # nothing sent: nothing to wait for
        for i in lanes[0]:
            outcomes[i] = solve_block(self._lane0(jobs[i].shape), jobs[i])
        answers: list[SolveOutcome] | None = None
        if helper is not None:
            answers = helper.receive("solved", HELPER_TIMEOUT_S)
        if answers is None or len(answers) != len(lanes[1]):
            if self._helper is not None and not self._lane1_moved:
                _log.warning("MPC lane 1 continues in this process with new solvers: the "
                             "mission's records now differ from an uninterrupted run's")
                self._lane1_moved = True
            answers = [solve_block(self._lane1(jobs[i].shape), jobs[i]) for i in lanes[1]]
        outcomes.update(zip(lanes[1], answers, strict=True))
        ordered = [outcomes[i] for i in range(len(jobs))]
        self._iterations = {key: out.iterations for (key, _), out in
                            zip(keyed_jobs, ordered, strict=True)}
        return ordered

    def deal(self, keyed_jobs: Sequence[tuple[Any, SolveJob]]) -> list[list[int]]:
        """Job indices per lane: the costliest expected solve first, each to the lane with the
        least expected work (ties: lane 0, then the blocks' order). Deterministic: the cost is
        the previous tick's iterations times a per-iteration cost of the shape."""
        return deal_by_cost([expected_cost(job.shape, self._iterations.get(key))
                             for key, job in keyed_jobs])

    def reset(self, fresh_solvers: bool) -> None:
        """A new mission: forget the iteration counts (the deal starts from the shapes) and,
        with `fresh_solvers`, lane 1's solvers (the helper rebuilds its shapes before it
        solves again; the caller rebuilds lane 0's)."""
        self._iterations = {}
        if fresh_solvers:
            self._lane1.fresh(() if self.helpers_running else self._shapes)
            if self._helper is not None and self._helper.alive:
                self._helper.send(("rebuild", None))

    def close(self) -> None:
        """Stop the helper (also done when the pool is collected, and at exit); its lane goes
        on in this process, with new solvers."""
        self._finalizer()


def deal_by_cost(expected: Sequence[float]) -> list[list[int]]:
    """Indices per lane: the costliest first, each to the lane with the least expected work so
    far (ties: lane 0, then the order given)."""
    loads = [0.0] * LANES
    lanes: list[list[int]] = [[] for _ in range(LANES)]
    for i in sorted(range(len(expected)), key=lambda i: -expected[i]):
        lane = min(range(LANES), key=lambda k: loads[k])
        lanes[lane].append(i)
        loads[lane] += expected[i]
    return [sorted(lane) for lane in lanes]


def expected_cost(shape: Shape, iterations: int | None) -> float:
    """A block's expected solve time [about ms] for the deal: per iteration ~0.1 ms per
    quadrotor and 0.15 k + 0.05 k^2 ms for k bipeds (their band rows grow as k^2), plus two
    iterations' worth of fixed cost (fitted to large_area and paper_default solves, 2-core
    machine); a block not seen last tick counts 10 iterations."""
    nb, nq = shape
    per_iteration = 0.1 * nq + 0.15 * nb + 0.05 * nb * nb
    return per_iteration * (2 + (10 if iterations is None else iterations))


def _stop_helper(helper: HelperProcess | None) -> None:
    if helper is not None:
        helper.stop()


if __name__ == "__main__":  # the helper: `python -m sar_viz.planner.mpc.pool FD`
    # run the loop of the imported module, so what it pickles names `sar_viz.planner.mpc.pool.*`,
    # not `__main__.*` (which the parent could not unpickle)
    from sar_viz.planner.mpc import pool as mpc_pool
    mpc_pool._helper_main(helper_connection())
