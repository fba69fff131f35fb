"""The team MPC (paper Sec. VI, SPEC section 7): every biped and quadrotor over horizon N,
solved as independent blocks whose cost grows linearly with the team.

Robots are coupled only through the biped distance band (`sar_viz.planner.mpc.partition`): each tick
the team splits into blocks, each free quadrotor and biped alone and each group of bipeds that
carry together or could come within `d_l - eps` of each other within the horizon. The split is
exact: the band rows between two blocks can never be active, so the team's optimum is the
blocks' optima side by side. Each block is an NLP of its shape (`sar_viz.planner.mpc.block`: one
biped, one quadrotor, a group of k bipeds with their band rows), built once per shape and
reused; every tick only changes numbers (initial states, targets, terrain windows, quadrotor
ground heights, which pairs carry, the slope switch), never a problem, so 12 robots cost about
12 small solves instead of one large NLP, and nothing is rebuilt while the shapes repeat.

Warm starts and fallbacks work per block, from what each robot (and each biped pair) did last
tick, so a block whose membership changed starts from its members' previous plans. A failed
block falls back alone (its previous plan shifted, else a safe stop); `Plan.fallback` and
`Plan.status` report the worst block, `Plan.robot_fallback` and `Plan.blocks` each one.

A tick's blocks are dealt to two lanes with their own solvers, run one after the other or, with
`processes=2`, side by side in two processes (`sar_viz.planner.mpc.pool`): the same plans either
way.

The blocks' solver is FATROP (`DEFAULT_SOLVER`), which exploits the stage-wise structure;
IPOPT and CasADi's SQP methods remain selectable (`sar_viz.benchmarks.mpc_solvers` measures
them on the same block problems).

Terrain enters through a local window per biped (`SlopeWindow`, `sar_viz.planner.mpc.window`).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
import scipy.linalg

from sar_viz.config import BipedConfig, MPCConfig, QuadrotorConfig, Scenario
from sar_viz.kinds.dynamics import (
    BIPED_NU,
    QUAD_NX,
    lip_coefficients,
    lip_step,
    lip_stop_foot_m,
    quad_discretize,
    quad_hover_input,
    quad_step_linear,
)
from sar_viz.messages import BlockReport, Plan
from sar_viz.planner.mpc.block import (
    BAND_PENALTY,
    FEASIBILITY_TOL,
    SLACK_QUADRATIC,
    SOLVERS,
    BlockModels,
    BlockNLP,
    row_violation,
    simulate_biped,
    simulate_quad,
)
from sar_viz.planner.mpc.partition import biped_blocks
from sar_viz.planner.mpc.pool import BlockSolverPool, SolveJob, SolveOutcome
from sar_viz.planner.mpc.window import (
    WINDOW_DEGREE,
    SlopeWindow,
    window_parameters,
    window_points,
    window_spacing_m,
)

__all__ = [
    "BAND_PENALTY",
    "SLACK_QUADRATIC",
    "SOLVERS",
    "WINDOW_DEGREE",
    "DEFAULT_SOLVER",
    "BlockReport",
    "Plan",
    "SlopeWindow",
    "TeamMPC",
    "window_points",
    "window_spacing_m",
]

VIOLATION_TOL_M = 1e-3
"""A band or state bound exceeded by more than this (after slack) marks a plan infeasible."""
COLD_START_RESUMES = 2
"""A cold start that hits max_iter is resumed from its iterate up to this many times."""
WARM_START_RESUMES = 1
"""A warm start that hits max_iter with an infeasible iterate is resumed this many times."""
CONSISTENCY_TOL_M = 0.3
"""A previous plan is reused as a fallback only if its step 1 is this close to the new state."""
DEFAULT_SOLVER = MPCConfig().solver
"""The blocks' solver: FATROP, measured fastest with a converged plan cost (see
`sar_viz.benchmarks.mpc_solvers` and the table in docs/speed.md)."""
_FALLBACK_RANK = {None: 0, "shifted": 1, "stop": 2}


# ---------------------------------------------------------------------------------------------
# Plan: what one tick returns
# ---------------------------------------------------------------------------------------------


@dataclass
class _Block:
    """One block's instance this tick: its NLP, robots, parameters and result."""

    nlp: BlockNLP
    robots: tuple[str, ...]
    x0: dict[str, np.ndarray]
    wins: dict[str, SlopeWindow]
    carrying: set[frozenset[str]]
    p: np.ndarray
    ubg: np.ndarray
    w: np.ndarray = field(default_factory=lambda: np.zeros(0))
    status: str = ""
    ok: bool = False
    fallback: str | None = None
    iterations: int = 0
    solve_ms: float = 0.0


# ---------------------------------------------------------------------------------------------
# The MPC
# ---------------------------------------------------------------------------------------------


class TeamMPC:
    """The team's MPC over horizon N (paper Sec. VI), solved as independent blocks."""

    def __init__(
        self,
        scenario: Scenario,
        solver_options: Mapping[str, object] | None = None,
        *,
        solver: str | None = None,
        split: bool = True,
        processes: int = 1,
    ):
        """`solver_options` update the nlpsol options of every block (e.g. a tight reference
        solve); `solver` is one of `SOLVERS`, by default the scenario's `mpc.solver`, or IPOPT
        when the options are IPOPT's (`ipopt.*` keys: what they were written for before FATROP
        became the default); `split=False` plans the whole team as one block (the monolithic NLP: a
        reference for tests and benchmarks); `processes=2` solves the blocks of a tick on two
        processes (`sar_viz.planner.mpc.pool`: the same plans as one, to the bit; `close()` stops
        the helper)."""
        t0 = time.perf_counter()
        if solver is None:
            ipopt_keys = any(str(k).startswith("ipopt.") for k in (solver_options or {}))
            solver = "ipopt" if ipopt_keys else scenario.mpc.solver
        if solver not in SOLVERS:
            raise ValueError(f"unknown MPC solver {solver!r}; expected one of {', '.join(SOLVERS)}")
        self.scenario = scenario
        self.cfg: MPCConfig = scenario.mpc
        self.biped: BipedConfig = scenario.biped
        self.quad: QuadrotorConfig = scenario.quadrotor
        self.horizon = self.cfg.horizon
        self.step_s = self.cfg.step_s
        self.solver = solver
        self.split = split
        self.biped_ids = tuple(r.id for r in scenario.robots_of("biped"))
        self.quad_ids = tuple(r.id for r in scenario.robots_of("quadrotor"))
        self.pairs = tuple(
            (a, b) for i, a in enumerate(self.biped_ids) for b in self.biped_ids[i + 1 :]
        )
        """Every biped pair (the band's rows, wherever they are solved)."""
        self.a_d, self.b_d, self.c_d = quad_discretize(self.quad, self.step_s)
        self.u_hover = quad_hover_input(self.quad)
        self._hold_gain = _hover_lqr_gain(self.a_d, self.b_d)
        self.models = BlockModels(
            self.cfg, self.biped, self.quad, self.a_d, self.b_d, self.c_d, self.u_hover
        )
        self._solver_options = dict(solver_options or {})
        self._nlps: dict[tuple[int, int], BlockNLP] = {}
        self.builds: Counter[tuple[int, int]] = Counter()
        """How often each block shape (n_bipeds, n_quads) was built: once, and again after each
        `reset` that follows a solve (see `reset`)."""
        self._solved = False
        """A block solver has run since the solvers were built."""
        # what every tick starts from: per robot and per biped pair, so blocks may regroup
        self._warm: dict[str, dict[str, dict[str, np.ndarray]]] = {}
        self._warm_pair: dict[frozenset[str], dict[str, dict[str, np.ndarray]]] = {}
        self._executing: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._block_of: dict[str, frozenset[str]] = {}
        # a helper process, if any, builds the same shapes meanwhile
        self._pool = BlockSolverPool(self._nlp_for, self.models, self.solver,
                                     self._solver_options, self._expected_shapes(), processes)
        for shape in self._expected_shapes():
            self._nlp_for(shape)
        self.build_ms = (time.perf_counter() - t0) * 1e3
        """Wall time of the constructor, which builds the shapes every mission needs [ms]."""

    # -- blocks ----------------------------------------------------------------------------------
    def _expected_shapes(self) -> list[tuple[int, int]]:
        """Built up front: a free biped, a carrying pair, a free quadrotor (larger groups of
        bipeds are built the first time they occur)."""
        nb, nq = len(self.biped_ids), len(self.quad_ids)
        if not self.split:
            return [(nb, nq)]
        shapes = [(1, 0)] if nb else []
        shapes += [(2, 0)] if nb >= 2 else []
        shapes += [(0, 1)] if nq else []
        return shapes

    def _nlp_for(self, shape: tuple[int, int]) -> BlockNLP:
        nlp = self._nlps.get(shape)
        if nlp is None:
            nlp = BlockNLP(*shape, self.models, self.solver, self._solver_options)
            self._nlps[shape] = nlp
            self.builds[shape] += 1
        return nlp

    @property
    def helper_pid(self) -> int | None:
        """The helper process's id while it runs (None: one process)."""
        return self._pool.helper_pid()

    def helper_peak_rss_mb(self) -> float | None:
        """The helper's peak resident memory so far [MB] (None: no helper runs)."""
        return self._pool.helper_peak_rss_mb()

    @property
    def processes(self) -> int:
        """Processes solving the blocks: this one, and the helper while it runs."""
        return 1 + self._pool.helpers_running

    def close(self) -> None:
        """Stop the helper process (a closed MPC solves in this process only)."""
        self._pool.close()

    def prebuild(self, max_group: int | None = None) -> None:
        """Build the shapes of biped groups of up to `max_group` bipeds (default: the whole
        team's) now, instead of the first tick such a group forms: each shape costs a build
        of roughly 0.2-0.5 s per biped in it, once."""
        if not self.split:
            return
        largest = len(self.biped_ids) if max_group is None else min(max_group, len(self.biped_ids))
        for k in range(1, largest + 1):
            self._nlp_for((k, 0))

    @property
    def block_build_ms(self) -> dict[tuple[int, int], float]:
        """Build time of each block shape built so far [ms]."""
        return {shape: nlp.build_ms for shape, nlp in self._nlps.items()}

    def partition(
        self, states: Mapping[str, np.ndarray], carrying: set[frozenset[str]]
    ) -> list[tuple[str, ...]]:
        """The blocks for these states: bipeds grouped by `mpc_partition.biped_blocks`, each
        quadrotor alone (or, with `split=False`, the whole team)."""
        if not self.split:
            return [self.biped_ids + self.quad_ids]
        xy = {b: np.asarray(states[b], dtype=float)[:2] for b in self.biped_ids}
        v = {b: float(np.asarray(states[b], dtype=float)[3]) for b in self.biped_ids}
        groups = biped_blocks(xy, v, carrying, self.biped, self.cfg, self._block_of)
        return groups + [(q,) for q in self.quad_ids]

    # -- solve -----------------------------------------------------------------------------------
    def solve(
        self,
        states: Mapping[str, np.ndarray],
        targets: Mapping[str, tuple[float, float]],
        windows: Mapping[str, SlopeWindow],
        carrying_pairs: set[frozenset[str]] | frozenset[frozenset[str]] = frozenset(),
        quad_ground_m: Mapping[str, float] | None = None,
        slope_cost: bool | None = None,
    ) -> Plan:
        """Plan for the horizon from the measured states. Never raises on a bad instance.

        Missing targets hold the robot where it is; a missing window is level ground; a missing
        ground height is 0 m; `slope_cost=None` follows `scenario.mpc.slope_cost`.
        """
        t0 = time.perf_counter()
        ids = self.biped_ids + self.quad_ids
        x0 = {rid: np.asarray(states[rid], dtype=float).ravel() for rid in ids}
        wins = {
            rid: windows.get(rid) or SlopeWindow.flat(np.nan_to_num(x0[rid][:2]), self.cfg)
            for rid in self.biped_ids
        }
        carrying = {frozenset(c) for c in carrying_pairs}
        slope_on = self.cfg.slope_cost if slope_cost is None else bool(slope_cost)
        ground = quad_ground_m or {}
        blocks = [
            self._prepare_block(members, x0, targets, wins, carrying, ground, slope_on)
            for members in self.partition(x0, carrying)
        ]
        # every block's start is read before any block's result is stored: the blocks are
        # independent, so they may be solved in any order and in any process
        jobs: list[tuple[_Block, SolveJob]] = []
        for blk in blocks:
            t1 = time.perf_counter()
            job = self._job(blk)
            blk.solve_ms += (time.perf_counter() - t1) * 1e3
            if job is not None:
                jobs.append((blk, job))
        self._solved = self._solved or bool(jobs)
        outcomes = self._pool.solve([(blk.robots, job) for blk, job in jobs])
        for (blk, _), out in zip(jobs, outcomes, strict=True):
            t1 = time.perf_counter()
            self._finish(blk, out)
            blk.solve_ms += out.solve_ms + (time.perf_counter() - t1) * 1e3
        self._block_of = {rid: frozenset(b.robots) for b in blocks for rid in b.robots}
        live_pairs = {frozenset(pair) for b in blocks for pair in _pairs_of(b)}
        self._warm_pair = {k: v for k, v in self._warm_pair.items() if k in live_pairs}
        return self._merge(blocks, x0, carrying, t0)

    def _prepare_block(
        self,
        members: Sequence[str],
        x0_all: Mapping[str, np.ndarray],
        targets: Mapping[str, object],
        wins_all: Mapping[str, SlopeWindow],
        carrying: set[frozenset[str]],
        ground: Mapping[str, float],
        slope_on: bool,
    ) -> _Block:
        """The block's instance: its NLP (built on first use of the shape), parameters and
        the band's upper bounds of its carrying pairs."""
        t0 = time.perf_counter()
        bipeds = tuple(r for r in members if r in wins_all)
        robots = bipeds + tuple(r for r in members if r not in wins_all)
        nlp = self._nlp_for((len(bipeds), len(robots) - len(bipeds)))
        x0 = {rid: x0_all[rid] for rid in robots}
        p = np.zeros(nlp.n_p)
        p[nlp.p_slope_on] = 1.0 if slope_on else 0.0
        for rid, slot in zip(robots, nlp.slots, strict=True):
            p[slot.p_x0] = x0[rid]
            p[slot.p_target] = np.asarray(targets.get(rid, x0[rid][:2]), dtype=float)
            if slot.kind == "biped":
                assert slot.p_bearing is not None
                p[slot.p_extra] = window_parameters(wins_all[rid], self.cfg)
                p[slot.p_bearing] = _bearing(x0[rid][:2], p[slot.p_target])
            else:
                p[slot.p_extra] = ground.get(rid, 0.0)
        ubg = nlp.ubg.copy()
        upper2 = (self.cfg.d_upper_m + self.cfg.eps_m) ** 2
        for pair in nlp.pairs:
            if frozenset((robots[pair.a], robots[pair.b])) in carrying:
                ubg[pair.g["band"][:, 1]] = upper2
        blk = _Block(nlp, robots, x0, {b: wins_all[b] for b in bipeds},
                     {c for c in carrying if c <= set(robots)}, p, ubg)
        blk.solve_ms = (time.perf_counter() - t0) * 1e3
        return blk

    def _job(self, blk: _Block) -> SolveJob | None:
        """The block's solve as numbers (None: nothing to solve; the block has fallen back)."""
        if not np.all(np.isfinite(blk.p)):
            self._fallback(blk, "non-finite input")
            return None
        cold = any(rid not in self._warm for rid in blk.robots)
        w0, lam_x0, lam_g0 = self._initial_guess(blk)
        rti = self.solver.startswith("rti_")
        # a cold start may take more than max_iter: resume from the iterate (a warm start);
        # so may a warm start that stopped infeasible (rare: a hard tick of a carrying pair);
        # real-time iteration does one iteration a tick, but converges a cold start first
        if rti:
            resumes = self.cfg.max_iter if cold else 0
        else:
            resumes = COLD_START_RESUMES if cold else WARM_START_RESUMES
        return SolveJob((blk.nlp.n_bipeds, blk.nlp.n_quads), w0, lam_x0, lam_g0, blk.p,
                        blk.ubg, resumes, keep_feasible=not cold and not rti, rti=rti)

    def _finish(self, blk: _Block, out: SolveOutcome) -> None:
        """The block's plan from its solve: the iterate if it is usable, else a fallback."""
        nlp = blk.nlp
        rti = self.solver.startswith("rti_")
        raw = out.raw
        if raw is None:
            self._forget(blk)
            self._fallback(blk, out.error or "solver error", out.iterations)
            return
        iters = out.iterations
        w = raw.w
        violation = row_violation(nlp, raw.g, blk.ubg)
        finite = bool(np.all(np.isfinite(w))) and float(np.max(np.abs(w), initial=0.0)) < 1e6
        # even an unconverged iterate is the best start for the next tick (the robots move
        # little in a step), so a hard instance converges over a few ticks
        if finite:
            self._remember(blk, raw)
        else:
            self._forget(blk)
        if rti and finite:
            # one SQP iteration satisfies the dynamics only to first order: the plan is its
            # inputs re-simulated through the models (what the robots will do), checked below
            w = self._pack(
                blk, {rid: w[s.w["u"]] for rid, s in zip(blk.robots, nlp.slots, strict=True)}
            )
            violation = 0.0
        # an iterate stopped at max_iter is kept if feasible: IPOPT's iterates are interior
        converged = raw.converged or raw.at_max_iter
        if not (finite and converged and violation <= FEASIBILITY_TOL):
            self._fallback(blk, raw.status, iters)
            return
        if rti and self._block_violations(blk, w):
            self._fallback(blk, raw.status, iters)
            return
        blk.w, blk.status, blk.ok, blk.fallback, blk.iterations = w, raw.status, True, None, iters
        self._set_executing(blk)

    def reset(self) -> None:
        """Forget the previous solutions and plans (the next solve is a cold start), and the
        solvers' own state: FATROP keeps some from one solve to the next
        (`sar_viz.planner.mpc.pool`),
        so after solves every shape is built afresh (~0.5 s for the three every mission needs;
        larger groups when they next occur), and a reset mission is the same as a new one."""
        self._warm, self._warm_pair, self._executing, self._block_of = {}, {}, {}, {}
        fresh = self._solved
        if fresh:
            self._nlps = {}
            for shape in self._expected_shapes():
                self._nlp_for(shape)
            self._solved = False
        self._pool.reset(fresh_solvers=fresh)

    # -- warm starts -------------------------------------------------------------------------------
    def _remember(self, blk: _Block, raw: SimpleNamespace) -> None:
        """Store the iterate per robot and per biped pair: primal, bound and row multipliers."""
        for rid, slot in zip(blk.robots, blk.nlp.slots, strict=True):
            self._warm[rid] = _take(slot.w, slot.g, raw)
        for pair in blk.nlp.pairs:
            key = frozenset((blk.robots[pair.a], blk.robots[pair.b]))
            self._warm_pair[key] = _take(pair.w, pair.g, raw)

    def _forget(self, blk: _Block) -> None:
        for rid in blk.robots:
            self._warm.pop(rid, None)
        for pair in blk.nlp.pairs:
            self._warm_pair.pop(frozenset((blk.robots[pair.a], blk.robots[pair.b])), None)

    def _initial_guess(self, blk: _Block) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each robot's and pair's previous iterate shifted one step (primal and duals), where
        there is one; else a heuristic rollout (robots) or the slacks it needs (pairs)."""
        nlp = blk.nlp
        w0, lam_x0, lam_g0 = np.zeros(nlp.n_w), np.zeros(nlp.n_w), np.zeros(nlp.n_g)
        later = np.minimum(np.arange(self.horizon) + 1, self.horizon - 1)
        for rid, slot in zip(blk.robots, nlp.slots, strict=True):
            warm = self._warm.get(rid)
            if warm is not None:
                _put(slot.w, slot.g, warm, later, w0, lam_x0, lam_g0)
                continue
            target = blk.p[slot.p_target]
            if slot.kind == "biped":
                xs, us = self._biped_rollout(blk.x0[rid], target)
            else:
                xs, us = self._quad_rollout(blk.x0[rid], target, float(blk.p[slot.p_extra][0]))
                speed2 = np.sum(xs[1:, 3:5] ** 2, axis=1)  # slacks that satisfy the bounds
                w0[slot.w["slack"][:, 0]] = np.maximum(speed2 - self.quad.v_max_mps**2, 0.0)
            w0[slot.w["x"]] = xs[1:]
            w0[slot.w["u"]] = us
        lower2 = (self.cfg.d_lower_m - self.cfg.eps_m) ** 2
        for pair in nlp.pairs:
            key = frozenset((blk.robots[pair.a], blk.robots[pair.b]))
            warm_pair = self._warm_pair.get(key)
            if warm_pair is not None:
                _put(pair.w, pair.g, warm_pair, later, w0, lam_x0, lam_g0)
                continue
            xa, xb = (w0[nlp.slots[i].w["x"][:, :2]] for i in (pair.a, pair.b))
            d2 = np.sum((xa - xb) ** 2, axis=1)
            w0[pair.w["lo"][:, 0]] = np.maximum(lower2 - d2, 0.0)
            w0[pair.w["hi"][:, 0]] = np.maximum(d2 - blk.ubg[pair.g["band"][:, 1]], 0.0)
        return w0, lam_x0, lam_g0

    def _biped_rollout(self, x0: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Turn toward the target and walk at 3/4 of v_max (level ground): a cold-start guess."""
        _, ch, b_sh = lip_coefficients(self.biped, self.step_s)
        dth = math.radians(self.biped.dtheta_max_deg)
        v_ref = 0.75 * self.biped.v_max_mps
        xs, us = [x0], []
        for _ in range(self.horizon):
            x = xs[-1]
            bearing = math.atan2(target[1] - x[1], target[0] - x[0])
            turn = float(np.clip(_wrap(bearing - x[4]), -dth, dth))
            u_f = float(
                np.clip((ch * x[3] - v_ref) / b_sh, self.biped.foot_min_m, self.biped.foot_max_m)
            )
            us.append(np.array([u_f, turn]))
            xs.append(np.asarray(lip_step(x, us[-1], 0.0, self.biped, self.step_s)))
        return np.array(xs), np.array(us)

    def _quad_rollout(
        self, x0: np.ndarray, goal_xy: np.ndarray, ground_m: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """LQR toward a hover at goal_xy (error clipped so speeds stay near v_max)."""
        goal = np.zeros(QUAD_NX)
        goal[:2] = goal_xy
        goal[2] = ground_m + self.quad.cruise_altitude_m
        tilt = self.quad.tilt_max_rad
        xs, us = [x0], []
        for _ in range(self.horizon):
            x = xs[-1]
            err = x - goal
            err[:3] = np.clip(err[:3], -1.0, 1.0)
            u = self.u_hover - self._hold_gain @ err
            u = np.clip(u, [-tilt, -tilt, 0.0], [tilt, tilt, 2.0 * self.u_hover[2]])
            us.append(u)
            xs.append(np.asarray(quad_step_linear(x, u, self.a_d, self.b_d, self.c_d)))
        return np.array(xs), np.array(us)

    # -- fallbacks ---------------------------------------------------------------------------------
    def _fallback(self, blk: _Block, status: str, iterations: int = 0) -> None:
        """The block's plans being executed, shifted one step, if they still fit the measured
        states and keep the block's band and bounds; else a safe stop of the block.

        Either is re-simulated from the measured states through the numpy twins of the NLP's
        dynamics, so the plan returned is always dynamically consistent; it becomes the plan
        being executed, so consecutive failures shift it again. Other blocks are unaffected:
        any plan of a block keeps its robots within their reach, so the band between blocks
        still cannot bind.
        """
        prev = {rid: self._executing.pop(rid, None) for rid in blk.robots}
        consistent = all(np.all(np.isfinite(x)) for x in blk.x0.values())
        blk.x0 = {rid: np.nan_to_num(x) for rid, x in blk.x0.items()}
        blk.p = np.nan_to_num(blk.p)
        blk.status, blk.ok, blk.iterations = status, False, iterations
        if consistent and all(
            old is not None and np.linalg.norm(old[0][0, :2] - blk.x0[rid][:2]) <= CONSISTENCY_TOL_M
            for rid, old in prev.items()
        ):
            inputs = {
                rid: np.vstack([old[1][1:], self._stop_inputs(rid, old[0][-1])[:1]])
                for rid, old in prev.items()
                if old is not None
            }
            w = self._pack(blk, inputs)
            if not self._block_violations(blk, w):
                blk.w, blk.fallback = w, "shifted"
                self._set_executing(blk)
                return
        inputs = {rid: self._stop_inputs(rid, blk.x0[rid]) for rid in blk.robots}
        blk.w, blk.fallback = self._pack(blk, inputs), "stop"
        self._set_executing(blk)

    def _set_executing(self, blk: _Block) -> None:
        for rid, slot in zip(blk.robots, blk.nlp.slots, strict=True):
            self._executing[rid] = (blk.w[slot.w["x"]].copy(), blk.w[slot.w["u"]].copy())

    def _stop_inputs(self, rid: str, x: np.ndarray) -> np.ndarray:
        """Bipeds: one decelerating foot placement, then standing; quadrotors: hover in place."""
        if rid in self.biped_ids:
            us = np.zeros((self.horizon, BIPED_NU))
            us[0, 0] = lip_stop_foot_m(float(x[3]), self.biped, self.step_s)
            return us
        ground = float(x[2]) - self.quad.cruise_altitude_m  # hold the current altitude
        return self._quad_rollout(x, x[:2], ground)[1]

    def _pack(self, blk: _Block, inputs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Decision vector of inputs rolled out from the block's states through the numpy
        twins (slacks 0)."""
        w = np.zeros(blk.nlp.n_w)
        for rid, slot in zip(blk.robots, blk.nlp.slots, strict=True):
            us = inputs[rid]
            if slot.kind == "biped":
                xs = simulate_biped(blk.x0[rid], us, blk.wins[rid].gradient, self.models)
            else:
                xs = simulate_quad(blk.x0[rid], us, self.models)
            w[slot.w["x"]] = xs
            w[slot.w["u"]] = us
        return w

    def _block_violations(self, blk: _Block, w: np.ndarray) -> list[str]:
        states = {
            rid: np.vstack([blk.x0[rid][None, :], w[slot.w["x"]]])
            for rid, slot in zip(blk.robots, blk.nlp.slots, strict=True)
        }
        return self._violations(states, blk.carrying)[0]

    # -- plan assembly -----------------------------------------------------------------------------
    def _merge(
        self,
        blocks: list[_Block],
        x0: Mapping[str, np.ndarray],
        carrying: set[frozenset[str]],
        t0: float,
    ) -> Plan:
        states, inputs, costs, lateral = {}, {}, {}, {}
        robot_fallback: dict[str, str | None] = {}
        total = 0.0
        for blk in blocks:
            nlp = blk.nlp
            terms, objective, lat_flat = (
                np.asarray(v).ravel() for v in nlp.terms_fn(blk.w, blk.p)
            )
            total += float(objective[0])
            lat = lat_flat.reshape(nlp.n_bipeds, self.horizon)
            block_costs: dict[int, dict[str, float]] = {}
            for (s, name), value in zip(nlp.term_names, terms, strict=True):
                block_costs.setdefault(s, {})[name] = float(value)
            for s, (rid, slot) in enumerate(zip(blk.robots, nlp.slots, strict=True)):
                states[rid] = np.vstack([blk.x0[rid][None, :], blk.w[slot.w["x"]]])
                inputs[rid] = blk.w[slot.w["u"]].copy()
                costs[rid] = block_costs.get(s, {})
                if slot.kind == "biped":
                    lateral[rid] = lat[s].copy()
                robot_fallback[rid] = blk.fallback
        order = self.biped_ids + self.quad_ids
        violations, band = self._violations(states, carrying)
        worst = max(blocks, key=_severity)
        return Plan(
            states={rid: states[rid] for rid in order},
            inputs={rid: inputs[rid] for rid in order},
            costs={rid: costs[rid] for rid in order},
            lateral_slope={rid: lateral[rid] for rid in self.biped_ids},
            status=worst.status,
            ok=all(b.ok for b in blocks),
            fallback=worst.fallback,
            feasible=not violations,
            band_violation_m=band,
            iterations=max(b.iterations for b in blocks),
            solve_ms=(time.perf_counter() - t0) * 1e3,
            total_cost=total,
            violations=tuple(violations),
            robot_fallback={rid: robot_fallback[rid] for rid in order},
            blocks=tuple(
                BlockReport(b.robots, b.status, b.ok, b.fallback, b.iterations, b.solve_ms)
                for b in blocks
            ),
        )

    def _violations(
        self, states: Mapping[str, np.ndarray], carrying: set[frozenset[str]]
    ) -> tuple[list[str], float]:
        """Band and state-bound violations of a plan over steps 1..N, checked in numpy, between
        every two bipeds present in `states` (whatever block planned them)."""
        cfg, out, worst = self.cfg, [], 0.0
        bipeds = [b for b in self.biped_ids if b in states]
        for i, a in enumerate(bipeds):
            for b in bipeds[i + 1 :]:
                d = np.linalg.norm(states[a][1:, :2] - states[b][1:, :2], axis=1)
                lo = float(np.max((cfg.d_lower_m - cfg.eps_m) - d))
                hi = float(np.max(d - (cfg.d_upper_m + cfg.eps_m)))
                if lo > VIOLATION_TOL_M:
                    out.append(f"band_lower:{a}|{b}")
                if frozenset((a, b)) in carrying and hi > VIOLATION_TOL_M:
                    out.append(f"band_upper:{a}|{b}")
                else:
                    hi = 0.0
                worst = max(worst, lo, hi)
        for rid in bipeds:
            v = states[rid][1:, 3]
            if np.any(v > self.biped.v_max_mps + VIOLATION_TOL_M) or np.any(
                v < self.biped.v_min_mps - VIOLATION_TOL_M
            ):
                out.append(f"velocity:{rid}")
        for rid in self.quad_ids:
            if rid in states:
                speed = np.linalg.norm(states[rid][1:, 3:5], axis=1)
                if np.any(speed > self.quad.v_max_mps + VIOLATION_TOL_M):
                    out.append(f"speed:{rid}")
        return out, max(worst, 0.0)


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


def _severity(blk: _Block) -> tuple[int, bool, bool]:
    """Orders blocks for `Plan.status`: worst fallback, then not ok, then not fully solved."""
    return (_FALLBACK_RANK[blk.fallback], not blk.ok, blk.status != "Solve_Succeeded")


def _pairs_of(blk: _Block) -> list[tuple[str, str]]:
    return [(blk.robots[p.a], blk.robots[p.b]) for p in blk.nlp.pairs]


def _take(
    w_idx: Mapping[str, np.ndarray], g_idx: Mapping[str, np.ndarray], raw: SimpleNamespace
) -> dict[str, dict[str, np.ndarray]]:
    """A robot's or pair's slice of an iterate: primal and bound multipliers per variable,
    row multipliers per row group (each (N, rows))."""
    return {
        "w": {n: raw.w[i] for n, i in w_idx.items()},
        "lam_x": {n: raw.lam_x[i] for n, i in w_idx.items()},
        "lam_g": {n: raw.lam_g[i] for n, i in g_idx.items()},
    }


def _put(
    w_idx: Mapping[str, np.ndarray],
    g_idx: Mapping[str, np.ndarray],
    warm: Mapping[str, Mapping[str, np.ndarray]],
    later: np.ndarray,
    w0: np.ndarray,
    lam_x0: np.ndarray,
    lam_g0: np.ndarray,
) -> None:
    """Write a stored slice shifted one step: step q takes step q+1, the last one repeats."""
    for n, i in w_idx.items():
        w0[i] = warm["w"][n][later]
        lam_x0[i] = warm["lam_x"][n][later]
    for n, i in g_idx.items():
        lam_g0[i] = warm["lam_g"][n][later]


def _bearing(xy: np.ndarray, target: np.ndarray, reach_m: float = 0.5) -> np.ndarray:
    """(unit vector from xy to target, squared distance); zeros within `reach_m`."""
    d = np.asarray(target, dtype=float) - np.asarray(xy, dtype=float)
    dist = float(np.hypot(d[0], d[1]))
    return np.array([d[0] / dist, d[1] / dist, dist**2]) if dist > reach_m else np.zeros(3)


def _hover_lqr_gain(a_d: np.ndarray, b_d: np.ndarray) -> np.ndarray:
    """Discrete LQR gain of the hover linearization: the fallback position hold."""
    q = np.diag([1.0, 1.0, 2.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.01, 0.01])
    r = np.diag([20.0, 20.0, 1.0])
    s = scipy.linalg.solve_discrete_are(a_d, b_d, q, r)
    return np.linalg.solve(r + b_d.T @ s @ b_d, b_d.T @ s @ a_d)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
