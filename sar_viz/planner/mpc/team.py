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

`TeamMPC` is the composition: it partitions, prepares each block's instance
(`sar_viz.planner.mpc.instance`) and merges the plans; its collaborators keep the warm starts
(`warm`), the rollouts (`rollouts`), the fallbacks (`fallback`) and the plan checks (`checks`).
It takes its configuration sections and the team's ids (`TeamMPC.for_scenario` reads them off a
`Scenario`).
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Mapping, Sequence

import numpy as np

from sar_viz.config import AreaConfig, BipedConfig, MPCConfig, QuadrotorConfig, Scenario
from sar_viz.geo.areas import areas_of
from sar_viz.messages import BlockReport, Plan
from sar_viz.planner.mpc.block import (
    BAND_PENALTY,
    FEASIBILITY_TOL,
    SLACK_QUADRATIC,
    SOLVERS,
    BlockModels,
    row_violation,
)
from sar_viz.planner.mpc.checks import VIOLATION_TOL_M, PlanChecks
from sar_viz.planner.mpc.compiled import MAX_COMPILED_BIPEDS
from sar_viz.planner.mpc.fallback import CONSISTENCY_TOL_M, Fallbacks
from sar_viz.planner.mpc.instance import BlockInstance, severity
from sar_viz.planner.mpc.no_go import NO_GO_MARGIN_M, half_planes
from sar_viz.planner.mpc.partition import biped_blocks
from sar_viz.planner.mpc.pool import (
    LANES,
    BlockSolverPool,
    BlockSolvers,
    SolveJob,
    SolveOutcome,
    deal_by_cost,
    expected_cost,
)
from sar_viz.planner.mpc.rollouts import Rollouts
from sar_viz.planner.mpc.warm import WarmStarts
from sar_viz.planner.mpc.window import (
    WINDOW_DEGREE,
    SlopeWindow,
    window_parameters,
    window_points,
    window_spacing_m,
)

__all__ = [
    "BAND_PENALTY",
    "CONSISTENCY_TOL_M",
    "SLACK_QUADRATIC",
    "SOLVERS",
    "WINDOW_DEGREE",
    "DEFAULT_SOLVER",
    "BlockReport",
    "Plan",
    "SlopeWindow",
    "TeamMPC",
    "VIOLATION_TOL_M",
    "window_points",
    "window_spacing_m",
]

COLD_START_RESUMES = 2
"""A cold start that hits max_iter is resumed from its iterate up to this many times."""
WARM_START_RESUMES = 1
"""A warm start that hits max_iter with an infeasible iterate is resumed this many times."""
DEFAULT_SOLVER = MPCConfig().solver
"""The blocks' solver: FATROP, measured fastest with a converged plan cost (see
`sar_viz.benchmarks.mpc_solvers` and the table in docs/speed.md)."""


# ---------------------------------------------------------------------------------------------
# The MPC
# ---------------------------------------------------------------------------------------------


class TeamMPC:
    """The team's MPC over horizon N (paper Sec. VI), solved as independent blocks."""

    def __init__(
        self,
        mpc: MPCConfig,
        biped: BipedConfig,
        quad: QuadrotorConfig,
        *,
        biped_ids: Sequence[str],
        quad_ids: Sequence[str],
        solver_options: Mapping[str, object] | None = None,
        solver: str | None = None,
        split: bool = True,
        processes: int = 1,
        no_go_areas: Sequence[AreaConfig] = (),
        start_xy: Mapping[str, Sequence[float]] | None = None,
    ):
        """The MPC of a team of bipeds `biped_ids` and quadrotors `quad_ids` (the plans'
        order), with the scenario's `mpc`, `biped` and `quadrotor` sections; bipeds keep out
        of `no_go_areas` (a half-plane row per step, `sar_viz.planner.mpc.no_go`).
        `start_xy` (every biped's start position, standing) gives the blocks of the first
        tick, whose shapes are then built here instead of in that tick (see `_start_shapes`).

        `solver_options` update the nlpsol options of every block (e.g. a tight reference
        solve); `solver` is one of `SOLVERS`, by default `mpc.solver`, or IPOPT when the options
        are IPOPT's (`ipopt.*` keys: what they were written for before FATROP became the
        default); `split=False` plans the whole team as one block (the monolithic NLP: a
        reference for tests and benchmarks); `processes=2` solves the blocks of a tick on two
        processes (`sar_viz.planner.mpc.pool`: the same plans as one, to the bit; `close()` stops
        the helper)."""
        t0 = time.perf_counter()
        if solver is None:
            ipopt_keys = any(str(k).startswith("ipopt.") for k in (solver_options or {}))
            solver = "ipopt" if ipopt_keys else mpc.solver
        if solver not in SOLVERS:
            raise ValueError(f"unknown MPC solver {solver!r}; expected one of {', '.join(SOLVERS)}")
        self.cfg = mpc
        self.biped = biped
        self.quad = quad
        self.horizon = self.cfg.horizon
        self.step_s = self.cfg.step_s
        self.solver = solver
        self.split = split
        self.biped_ids = tuple(biped_ids)
        self.quad_ids = tuple(quad_ids)
        self.pairs = tuple(
            (a, b) for i, a in enumerate(self.biped_ids) for b in self.biped_ids[i + 1 :]
        )
        """Every biped pair (the band's rows, wherever they are solved)."""
        self.no_go = areas_of(no_go_areas)
        self.models = BlockModels.for_team(self.cfg, self.biped, self.quad,
                                           no_go=bool(self.no_go))
        self._no_go_reach_m = (self.horizon * self.step_s * max(abs(self.biped.v_max_mps),
                                                                 abs(self.biped.v_min_mps))
                               + NO_GO_MARGIN_M + self.cfg.window_half_m)
        """Areas farther than a biped walks in the horizon (plus room) get no active row."""
        self.a_d, self.b_d, self.c_d = self.models.a_d, self.models.b_d, self.models.c_d
        self.u_hover = self.models.u_hover
        self._solver_options = dict(solver_options or {})
        self._solvers = BlockSolvers(self.models, self.solver, self._solver_options)
        """Lane 0's solvers, built on first use of a shape; they also lay out every block."""
        self._solved = False
        """A block solver has run since the solvers were built."""
        rollouts = Rollouts(self.models)
        self._warm = WarmStarts(rollouts)
        """What every tick starts from: per robot and per biped pair, so blocks may regroup."""
        self._checks = PlanChecks(self.cfg, self.biped, self.quad, self.biped_ids, self.quad_ids)
        self._fallbacks = Fallbacks(rollouts, self._checks)
        self._block_of: dict[str, frozenset[str]] = {}
        self._start_lanes = self._start_shapes(start_xy)
        """Per lane, the shapes it builds up front besides the three (`_start_shapes`)."""
        # a helper process, if any, builds its lane's shapes meanwhile
        self._pool = BlockSolverPool(self._solvers, self.models, self.solver,
                                     self._solver_options, self._expected_shapes(lane=1),
                                     processes)
        for shape in self._expected_shapes():
            self._solvers(shape)
        self.build_ms = (time.perf_counter() - t0) * 1e3
        """Wall time of the constructor, which builds the shapes every mission needs [ms]."""

    @classmethod
    def for_scenario(
        cls,
        scenario: Scenario,
        solver_options: Mapping[str, object] | None = None,
        *,
        solver: str | None = None,
        split: bool = True,
        processes: int = 1,
    ) -> TeamMPC:
        """The MPC of the scenario's team: its sections and its robots' ids, in its order."""
        return cls(
            scenario.mpc, scenario.biped, scenario.quadrotor,
            biped_ids=tuple(r.id for r in scenario.robots_of("biped")),
            quad_ids=tuple(r.id for r in scenario.robots_of("quadrotor")),
            solver_options=solver_options, solver=solver, split=split, processes=processes,
            no_go_areas=scenario.environment.no_go_areas,
            start_xy={r.id: r.start[:2] for r in scenario.robots_of("biped")},
        )

    @property
    def builds(self) -> Counter[tuple[int, int]]:
        """How often each block shape (n_bipeds, n_quads) was built: once, and again after each
        `reset` that follows a solve (see `reset`)."""
        return self._solvers.builds

    # -- blocks ----------------------------------------------------------------------------------
    def _expected_shapes(self, lane: int | None = None) -> list[tuple[int, int]]:
        """Built up front: a free biped, a carrying pair, a free quadrotor, and what
        `_start_shapes` gives the lanes (`lane=1`: lane 1's only, the helper's). Other groups
        of bipeds are built the first time they occur."""
        nb, nq = len(self.biped_ids), len(self.quad_ids)
        if not self.split:
            return [(nb, nq)]
        shapes = [(1, 0)] if nb else []
        shapes += [(2, 0)] if nb >= 2 else []
        shapes += [(0, 1)] if nq else []
        lanes = range(len(self._start_lanes)) if lane is None else [lane]
        for k in lanes:
            shapes += [s for s in self._start_lanes[k] if s not in shapes]
        return shapes

    def _start_shapes(self, start_xy: Mapping[str, Sequence[float]] | None
                      ) -> list[list[tuple[int, int]]]:
        """What each lane builds up front besides the three shapes every mission needs: the
        shapes of the first tick's blocks that the first deal gives it (the bipeds stand at
        `start_xy`: no speed, no carrying pair, no previous blocks; each quadrotor a block),
        and the groups of three or more bipeds that the largest starting group can split into
        (up to `MAX_COMPILED_BIPEDS`): every one of them in lane 0, which also lays out every
        block, and in lane 1 those no larger than the second starting group or half the first.

        A new shape costs a tick its build and the load of its solver: on huge_area, whose
        ten bipeds start together, 1.4 s for ten at step 0 and 0.9 s for nine at step 33,
        and 0.35-0.45 s for four and five on large_area. Built here, that cost moves to the
        mission's start. A solver built before its first solve is in the state of one built
        for it, so the records do not change (tests/test_mpc.py)."""
        lanes: list[list[tuple[int, int]]] = [[] for _ in range(LANES)]
        if not self.split or start_xy is None or any(b not in start_xy for b in self.biped_ids):
            return lanes
        xy = {b: np.asarray(start_xy[b], dtype=float)[:2] for b in self.biped_ids}
        groups = biped_blocks(xy, dict.fromkeys(self.biped_ids, 0.0), (), self.biped, self.cfg)
        shapes = [(len(g), 0) for g in groups] + [(0, 1)] * len(self.quad_ids)
        for k, lane in enumerate(deal_by_cost([expected_cost(s, None) for s in shapes])):
            lanes[k] = [shapes[i] for i in lane]
        sizes = sorted((len(g) for g in groups), reverse=True) + [0, 0]
        splits = [(k, 0) for k in range(3, min(sizes[0] - 1, MAX_COMPILED_BIPEDS) + 1)]
        # the deal gives lane 0 the costliest block, mostly the largest, so lane 1 mostly gets
        # the second largest: no more than the second starting group or half of the first
        second = max(sizes[1], sizes[0] // 2)
        lanes[0] += [s for s in splits if s not in lanes[0]]
        lanes[1] += [s for s in splits if s not in lanes[1] and s[0] <= second]
        return lanes

    @property
    def helper_pid(self) -> int | None:
        """The helper process's id while it runs (None: one process)."""
        return self._pool.helper_pid()

    def helper_peak_rss_mb(self) -> float | None:
        """The helper's peak resident memory so far [MB] (None: no helper runs)."""
        return self._pool.helper_peak_rss_mb()

    def compiled_shapes(self) -> dict[tuple[int, int], bool]:
        """Each block shape built in this process so far, and whether its solver is the
        compiled one (`sar_viz.planner.mpc.compiled`; the helper loads the same cache)."""
        return {shape: nlp.compiled for shape, nlp in self._solvers.built.items()}

    def block_solvers(self) -> dict[tuple[int, int], str]:
        """Each block shape built in this process so far, and its solver ("fatrop" or
        "ipopt": FATROP's teams leave large biped blocks to IPOPT, `block.block_solver`)."""
        return {shape: nlp.solver_name for shape, nlp in self._solvers.built.items()}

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
            self._solvers((k, 0))

    @property
    def block_build_ms(self) -> dict[tuple[int, int], float]:
        """Build time of each block shape built so far [ms]."""
        return {shape: nlp.build_ms for shape, nlp in self._solvers.built.items()}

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
        ground height is 0 m; `slope_cost=None` follows `mpc.slope_cost`.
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
        jobs: list[tuple[BlockInstance, SolveJob]] = []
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
        self._warm.keep_pairs({frozenset(pair) for b in blocks for pair in b.pairs()})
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
    ) -> BlockInstance:
        """The block's instance: its NLP (built on first use of the shape), parameters and
        the band's upper bounds of its carrying pairs."""
        t0 = time.perf_counter()
        bipeds = tuple(r for r in members if r in wins_all)
        robots = bipeds + tuple(r for r in members if r not in wins_all)
        nlp = self._solvers((len(bipeds), len(robots) - len(bipeds)))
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
                if slot.p_no_go is not None:
                    p[slot.p_no_go] = self._half_planes(rid, x0[rid]).ravel()
            else:
                p[slot.p_extra] = ground.get(rid, 0.0)
        ubg = nlp.ubg.copy()
        upper2 = (self.cfg.d_upper_m + self.cfg.eps_m) ** 2
        for pair in nlp.pairs:
            if frozenset((robots[pair.a], robots[pair.b])) in carrying:
                ubg[pair.g["band"][:, 1]] = upper2
        blk = BlockInstance(nlp, robots, x0, {b: wins_all[b] for b in bipeds},
                            {c for c in carrying if c <= set(robots)}, p, ubg)
        blk.solve_ms = (time.perf_counter() - t0) * 1e3
        return blk

    def _half_planes(self, rid: str, x0: np.ndarray) -> np.ndarray:
        """A biped's no-go half-planes (3, N) about its predicted steps: its last iterate
        shifted one step (what the solve starts from), or, with none, where it stands."""
        warm = self._warm.robots.get(rid)
        if warm is not None:
            later = np.minimum(np.arange(self.horizon) + 1, self.horizon - 1)
            predicted = warm["w"]["x"][later][:, :2]
        else:
            predicted = np.tile(x0[:2], (self.horizon, 1))
        return half_planes(self.no_go, x0[:2], predicted, self._no_go_reach_m)

    def _job(self, blk: BlockInstance) -> SolveJob | None:
        """The block's solve as numbers (None: nothing to solve; the block has fallen back)."""
        if not np.all(np.isfinite(blk.p)):
            self._fallbacks.fall_back(blk, "non-finite input")
            return None
        cold = self._warm.is_cold(blk)
        w0, lam_x0, lam_g0 = self._warm.initial_guess(blk)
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

    def _finish(self, blk: BlockInstance, out: SolveOutcome) -> None:
        """The block's plan from its solve: the iterate if it is usable, else a fallback."""
        nlp = blk.nlp
        rti = self.solver.startswith("rti_")
        raw = out.raw
        if raw is None:
            self._warm.forget(blk)
            self._fallbacks.fall_back(blk, out.error or "solver error", out.iterations)
            return
        iters = out.iterations
        w = raw.w
        violation = row_violation(nlp, raw.g, blk.ubg)
        finite = bool(np.all(np.isfinite(w))) and float(np.max(np.abs(w), initial=0.0)) < 1e6
        # even an unconverged iterate is the best start for the next tick (the robots move
        # little in a step), so a hard instance converges over a few ticks
        if finite:
            self._warm.remember(blk, raw)
        else:
            self._warm.forget(blk)
        if rti and finite:
            # one SQP iteration satisfies the dynamics only to first order: the plan is its
            # inputs re-simulated through the models (what the robots will do), checked below
            w = self._fallbacks.pack(
                blk, {rid: w[s.w["u"]] for rid, s in zip(blk.robots, nlp.slots, strict=True)}
            )
            violation = 0.0
        # an iterate stopped at max_iter is kept if feasible: IPOPT's iterates are interior
        converged = raw.converged or raw.at_max_iter
        if not (finite and converged and violation <= FEASIBILITY_TOL):
            self._fallbacks.fall_back(blk, raw.status, iters)
            return
        if rti and self._checks.block_violations(blk, w):
            self._fallbacks.fall_back(blk, raw.status, iters)
            return
        blk.w, blk.status, blk.ok, blk.fallback, blk.iterations = w, raw.status, True, None, iters
        self._fallbacks.set_executing(blk)

    def reset(self) -> None:
        """Forget the previous solutions and plans (the next solve is a cold start), and the
        solvers' own state: FATROP keeps some from one solve to the next
        (`sar_viz.planner.mpc.pool`), so after solves every shape's solver is renewed
        (`BlockNLP.renew`: a fresh state without loading it again; every `MAX_RENEWALS`-th
        reset loads it anew, ~0.5 s for the three every mission needs), and a reset mission
        is the same as a new one."""
        self._warm.clear()
        self._fallbacks.clear()
        self._block_of = {}
        fresh = self._solved
        if fresh:
            self._solvers.fresh(self._expected_shapes())
            self._solved = False
        self._pool.reset(fresh_solvers=fresh)

    # -- plan assembly -----------------------------------------------------------------------------
    def _merge(
        self,
        blocks: list[BlockInstance],
        x0: Mapping[str, np.ndarray],
        carrying: set[frozenset[str]],
        t0: float,
    ) -> Plan:
        states, inputs, costs, lateral = {}, {}, {}, {}
        robot_fallback: dict[str, str | None] = {}
        total = 0.0
        for blk in blocks:
            nlp = blk.nlp
            terms, objective, lat_flat = nlp.terms_call(blk.w, blk.p)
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
        violations, band = self._checks.violations(states, carrying)
        worst = max(blocks, key=severity)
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

# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


def _bearing(xy: np.ndarray, target: np.ndarray, reach_m: float = 0.5) -> np.ndarray:
    """(unit vector from xy to target, squared distance); zeros within `reach_m`."""
    d = np.asarray(target, dtype=float) - np.asarray(xy, dtype=float)
    dist = float(np.hypot(d[0], d[1]))
    return np.array([d[0] / dist, d[1] / dist, dist**2]) if dist > reach_m else np.zeros(3)
