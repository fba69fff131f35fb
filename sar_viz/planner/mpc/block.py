"""One block of the team MPC (paper Sec. VI, SPEC section 7): the NLP of `n_b` bipeds and `n_q`
quadrotors over horizon N, with the distance band between every two of its bipeds.

A block NLP is built once per *shape* (n_b, n_q) and reused by every block of that shape, tick
after tick: which robots fill its slots, their states, targets, terrain windows and which pairs
carry a subject are all numbers (parameters and constraint bounds), never structure.

The NLP is laid out stage by stage, as optimal-control solvers want it (FATROP's
`structure_detection: manual`, and any Riccati-based QP): stage k holds the states x_k (none at
k = 0: the measured state is a parameter), then the "controls" u_k: the inputs of step k and
the slacks of the soft rows at step k; its constraint rows are the dynamics x_{k+1} - F(x_k, u_k)
(coefficient 1 on x_{k+1}, in the order of x_{k+1}) followed by the path rows of step k (the
quadrotor speed discs and the biped band). IPOPT is indifferent to the order.

Layout (labelled like casadi's race_car example): decision variables, objective, dynamics,
path constraints, solver.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any, cast

import casadi as ca
import numpy as np

from sar_viz.config import BipedConfig, MPCConfig, QuadrotorConfig
from sar_viz.kinds.dynamics import (
    BIPED_NU,
    BIPED_NX,
    QUAD_NU,
    QUAD_NX,
    lip_step,
    local_slopes,
    quad_discretize,
    quad_hover_input,
    quad_step_linear,
)
from sar_viz.planner.mpc import compiled as compiled_mod
from sar_viz.planner.mpc.buffered import BufferedCall
from sar_viz.planner.mpc.window import basis, fit_matrix

BAND_PENALTY = 1e4
"""L1 weight of the distance-band and quadrotor-speed slacks: an exact penalty (larger than any
multiplier the band takes in practice), so a feasible instance solves as if the bounds were hard
and an infeasible start (bipeds too close) gives the fastest recovery instead of a failure."""
SLACK_QUADRATIC = 1e2
"""Small quadratic slack weight: keeps the slack's curvature positive for IPOPT."""

MAX_RENEWALS = 8
"""Fresh solver states one loaded solver gives (`BlockNLP.renew`) before it is loaded again:
each keeps its predecessors' memories held, about what one state costs (bounded RSS)."""

SOLVERS = ("ipopt", "fatrop", "sqp_qrqp", "sqp_osqp", "rti_qrqp", "rti_osqp")
"""Solvers a block can use. `sqp_*`: CasADi's `sqpmethod` to convergence with that QP solver;
`rti_*`: one warm-started SQP iteration per tick (real-time iteration). Measured on the same
block problems (`sar_viz.benchmarks.mpc_solvers`): FATROP is the fastest with a converged cost;
IPOPT is about 1.5-2x slower per block; the SQP variants fall back on many biped blocks (qrqp
cycles on a singular KKT system, casadi issues #3141 / #2350; osqp's accuracy leaves the
dynamics violated beyond `FEASIBILITY_TOL`), and one SQP iteration a tick leaves cost gaps of
up to 30-75 %."""
FEASIBILITY_TOL = 1e-4
"""Largest constraint violation of an accepted iterate (same units as the constraints)."""
MAX_ITER_STATUSES = frozenset({"Maximum_Iterations_Exceeded", "Maximum_Iterations_Reached"})
"""Statuses of an iterate stopped at its iteration cap (IPOPT/FATROP, sqpmethod)."""
OK_STATUSES = frozenset({"Solve_Succeeded", "Solved_To_Acceptable_Level"})
_FATROP_STATUS = {"0": "Solve_Succeeded", "1": "Maximum_Iterations_Exceeded"}
"""FATROP's return flags (0: converged, 1: iteration cap, measured with max_iter = 2)."""
CA_OPS = SimpleNamespace(fmax=ca.fmax, fmin=ca.fmin, stack=lambda p: ca.horzcat(*p))
"""Array namespace of `sar_viz.planner.mpc.window.basis` for CasADi symbols."""


@dataclass(frozen=True)
class BlockModels:
    """Model constants every block of a team shares (computed once per `TeamMPC`)."""

    cfg: MPCConfig
    """Horizon, step, weights, band, window size."""
    biped: BipedConfig
    """LIP parameters and bounds."""
    quad: QuadrotorConfig
    """Quadrotor parameters and bounds."""
    a_d: np.ndarray
    """Quadrotor exact-ZOH state matrix."""
    b_d: np.ndarray
    """Quadrotor exact-ZOH input matrix."""
    c_d: np.ndarray
    """Quadrotor exact-ZOH offset (gravity)."""
    u_hover: np.ndarray
    """Quadrotor hover input."""
    no_go: bool = False
    """The scenario has no-go areas: every biped gets one half-plane row per step
    (`sar_viz.planner.mpc.no_go`). Off, the NLP is exactly the one without them (the compiled
    solvers' cache and the bundled scenarios' records depend on it)."""

    @classmethod
    def for_team(cls, cfg: MPCConfig, biped: BipedConfig, quad: QuadrotorConfig,
                 no_go: bool = False) -> BlockModels:
        """The models of a team with these sections: the quadrotor's exact-ZOH discretization
        over one step and its hover input (`sar_viz.kinds.dynamics`); `no_go` as the field."""
        a_d, b_d, c_d = quad_discretize(quad, cfg.step_s)
        return cls(cfg, biped, quad, a_d, b_d, c_d, quad_hover_input(quad), no_go)


@dataclass(frozen=True)
class Slot:
    """Where one robot of a block lives in the block's NLP: indices into w, g and p."""

    kind: str
    """`biped` or `quadrotor`."""
    w: dict[str, np.ndarray]
    """Decision variables by name, each (N, rows) indices into w: `x` (states at steps 1..N),
    `u` (inputs at steps 0..N-1), quadrotors `slack` (speed slack at steps 1..N)."""
    g: dict[str, np.ndarray]
    """Constraint rows by name, each (N, rows) indices into g: `dyn`, quadrotors `speed`."""
    p_x0: np.ndarray
    """Parameter indices of the measured state."""
    p_target: np.ndarray
    """Parameter indices of the target (x, y)."""
    p_extra: np.ndarray
    """Biped: window origin and polynomial coefficients; quadrotor: ground height."""
    p_bearing: np.ndarray | None = None
    """Biped: unit vector to the target and the squared distance (0 within reach)."""
    p_no_go: np.ndarray | None = None
    """Biped in a scenario with no-go areas: the half-planes (n_x, n_y, d) of steps 1..N,
    a (3, N) parameter in row-major order: the row n . p_k + slack >= d."""


@dataclass(frozen=True)
class PairSlot:
    """The distance band between biped slots `a` and `b` of a block."""

    a: int
    """Index of the first biped's slot."""
    b: int
    """Index of the second biped's slot (a < b)."""
    w: dict[str, np.ndarray]
    """`slack`: (N, 1) indices of the band's slack, one per step for both bounds (see
    `BlockLayout._build_band`)."""
    g: dict[str, np.ndarray]
    """`band`: (N, 2) row indices, column 0 the lower bound, column 1 the upper (switched per
    tick through ubg)."""


@dataclass
class _Built:
    """One robot as the builder made it: its variables, rows, parameters and cost terms."""

    kind: str
    w: dict[str, _Var]
    g: dict[str, _Rows]
    params: dict[str, np.ndarray]
    terms: dict[str, ca.SX]
    traj: ca.SX
    """(nx, N + 1) measured state and planned states."""
    extra: ca.SX
    """Biped: lateral slopes at steps 1..N; quadrotor: its slack penalty."""
    penalty: ca.SX | None = None
    """Biped with no-go rows: their slack penalty."""


@dataclass
class _Var:
    sym: ca.SX
    lo: np.ndarray
    hi: np.ndarray
    first_stage: int
    role: str  # "x" or "u"
    idx: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=int))


@dataclass
class _Rows:
    rows: list[list[tuple[ca.SX, float, float]]]
    first_stage: int
    role: str  # "dyn" or "path"
    idx: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=int))


class _StagewiseBuilder:
    """Collects per-step variables and rows, then orders them stage by stage (see module doc).

    Everything created per step (N columns) is remembered with its (N, rows) indices, so that
    warm starts can shift primal and dual values by one step without knowing what they are.
    """

    def __init__(self, horizon: int):
        self.horizon = horizon
        self.vars: list[_Var] = []
        self.row_groups: list[_Rows] = []
        self.p: list[ca.SX] = []
        self.n_p = 0

    def variable(
        self, name: str, rows: int, lo: object, hi: object, first_stage: int, role: str
    ) -> tuple[ca.SX, _Var]:
        """A (rows, N) variable whose column q belongs to stage first_stage + q."""
        sym = ca.SX.sym(name, rows, self.horizon)
        var = _Var(
            sym,
            np.broadcast_to(np.asarray(lo, dtype=float), (rows,)).copy(),
            np.broadcast_to(np.asarray(hi, dtype=float), (rows,)).copy(),
            first_stage,
            role,
        )
        self.vars.append(var)
        return sym, var

    def parameter(self, name: str, rows: int, cols: int = 1) -> tuple[ca.SX, np.ndarray]:
        """A (rows, cols) parameter; its indices in row-major order of the symbol."""
        sym = ca.SX.sym(name, rows, cols)
        self.p.append(ca.vec(sym))
        idx = self.n_p + np.arange(rows * cols).reshape(cols, rows).T  # ca.vec is column-major
        self.n_p += rows * cols
        return sym, idx.ravel()

    def constrain_steps(
        self, rows: list[list[tuple[ca.SX, float, float]]], first_stage: int, role: str
    ) -> _Rows:
        """Per-step rows lo <= expr <= hi, rows[q] belonging to stage first_stage + q."""
        group = _Rows(rows, first_stage, role)
        self.row_groups.append(group)
        return group

    def finalize(self) -> SimpleNamespace:
        """Order w and g by stage; fill every variable's and row group's (N, rows) indices."""
        n_stages = self.horizon + 1
        w: list[ca.SX] = []
        g: list[ca.SX] = []
        lbw: list[float] = []
        ubw: list[float] = []
        lbg: list[float] = []
        ubg: list[float] = []
        nx, nu, ng = [0] * n_stages, [0] * n_stages, [0] * n_stages
        for var in self.vars:
            var.idx = np.zeros((self.horizon, var.sym.shape[0]), dtype=int)
        for group in self.row_groups:
            group.idx = np.zeros((self.horizon, len(group.rows[0])), dtype=int)
        for k in range(n_stages):
            for role, sizes in (("x", nx), ("u", nu)):
                for var in self.vars:
                    q = k - var.first_stage
                    if var.role != role or not 0 <= q < self.horizon:
                        continue
                    rows = var.sym.shape[0]
                    var.idx[q] = len(w) + np.arange(rows)
                    w.extend(var.sym[r, q] for r in range(rows))
                    lbw.extend(var.lo)
                    ubw.extend(var.hi)
                    sizes[k] += rows
            for role in ("dyn", "path"):
                for group in self.row_groups:
                    q = k - group.first_stage
                    if group.role != role or not 0 <= q < self.horizon:
                        continue
                    group.idx[q] = len(g) + np.arange(len(group.rows[q]))
                    for expr, lo, hi in group.rows[q]:
                        g.append(expr)
                        lbg.append(lo)
                        ubg.append(hi)
                    if role == "path":
                        ng[k] += len(group.rows[q])
        return SimpleNamespace(
            w=ca.vertcat(*w), g=ca.vertcat(*g), p=ca.vertcat(*self.p),
            lbw=np.array(lbw), ubw=np.array(ubw), lbg=np.array(lbg), ubg=np.array(ubg),
            nx=nx, nu=nu, ng=ng,
        )


def window_gradient_sx(
    x: ca.SX, y: ca.SX, origin: ca.SX, coef_x: ca.SX, coef_y: ca.SX, half_m: float
) -> tuple[ca.SX, ca.SX]:
    """(gx, gy) of the window polynomial at (x, y), symbolic in position and coefficients."""
    bx, by = basis(x, y, origin, half_m, coef_x.shape[0] - 1, CA_OPS)
    return ca.mtimes([bx, coef_x, by.T]), ca.mtimes([bx, coef_y, by.T])


def block_solver(solver: str, options: Mapping[str, object], n_bipeds: int,
                 cfg: MPCConfig) -> tuple[str, Mapping[str, object]]:
    """The solver of a block of `n_bipeds` bipeds and its option overrides: the team's, except
    that FATROP leaves blocks of `cfg.ipopt_from_bipeds` bipeds or more to IPOPT, with IPOPT's
    default options (the team's overrides are FATROP's)."""
    if solver == "fatrop" and n_bipeds >= cfg.ipopt_from_bipeds:
        return "ipopt", {}
    return solver, options


def default_solver_options(solver: str, cfg: MPCConfig) -> dict[str, Any]:
    """nlpsol options of each solver (see benchmarks/mpc.py for what they were measured at)."""
    if solver == "ipopt":
        return {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": cfg.max_iter,
            # measured: these loose optimality tolerances stop after ~5 warm-started iterations
            # with a cost within 0.03 % of a solve converged to 1e-10 (benchmarks/mpc.py); the
            # constraint tolerances stay tight, so plans are dynamically consistent
            "ipopt.tol": 1e-4,
            "ipopt.acceptable_tol": 1e-2,
            "ipopt.acceptable_iter": 1,
            "ipopt.constr_viol_tol": 1e-6,
            "ipopt.acceptable_constr_viol_tol": 1e-5,
            "ipopt.hessian_approximation": "exact",
            "ipopt.warm_start_init_point": "yes",
            "ipopt.warm_start_bound_push": 1e-6,
            "ipopt.warm_start_slack_bound_push": 1e-6,
            "ipopt.warm_start_mult_bound_push": 1e-6,
            "ipopt.mu_strategy": "adaptive",
        }
    if solver == "fatrop":
        # FATROP (casadi 3.8) takes no acceptable_* and no warm_start_* options: it starts from
        # the primal guess only, with its multipliers at their defaults
        return {
            "print_time": False,
            "expand": True,
            "structure_detection": "manual",
            "fatrop": {
                "print_level": 0,
                "max_iter": cfg.max_iter,
                "tol": 1e-4,
                "constr_viol_tol": 1e-6,
                "mu_init": 1e-2,
                "bound_push": 1e-6,
            },
        }
    if solver.startswith(("sqp_", "rti_")):
        qp = solver.split("_", 1)[1]
        qp_opts: dict[str, Any] = (
            {"print_iter": False, "print_header": False, "print_info": False,
             "error_on_fail": False}
            if qp == "qrqp"
            else {"osqp": {"verbose": False, "eps_abs": 1e-6, "eps_rel": 1e-6,
                           "max_iter": 4000, "polish": True},
                  "warm_start_primal": True, "warm_start_dual": True, "error_on_fail": False}
        )
        return {
            "print_time": False,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "error_on_fail": False,
            "qpsol": qp,
            "qpsol_options": qp_opts,
            "hessian_approximation": "exact",
            # the lateral-slope and heading terms make the Lagrangian's Hessian indefinite
            # away from the optimum; the QP solvers need a convex QP
            "convexify_strategy": "eigen-clip",
            "convexify_margin": 1e-6,
            # measured: the default 200 eigenvalue iterations do not converge on a pair block
            "max_iter_eig": 2000,
            "max_iter": 1 if solver.startswith("rti_") else cfg.max_iter,
            "tol_pr": 1e-6,
            "tol_du": 1e-4,
        }
    raise ValueError(f"unknown MPC solver {solver!r}; expected one of {', '.join(SOLVERS)}")


_LAYOUTS: dict[tuple[int, int, Hashable], BlockLayout] = {}
"""This process's block layouts by (n_bipeds, n_quads, the models' sections), oldest first."""
MAX_LAYOUTS = 32
"""Layouts kept (a mission uses a handful of shapes; a sweep's cells may change the models)."""


class BlockLayout:
    """The symbolic NLP of one block shape and its index maps: a pure function of the shape
    and the models, built once per process (`cached`) and shared by every `BlockNLP` of them."""

    def __init__(self, n_bipeds: int, n_quads: int, models: BlockModels):
        self.models = models
        self.horizon = models.cfg.horizon
        nlp = _StagewiseBuilder(self.horizon)
        slope_on, self.p_slope_on = nlp.parameter("slope_on", 1)
        built: list[_Built] = []
        penalty = ca.SX(0)
        for i in range(n_bipeds):
            built.append(self._build_biped(nlp, f"b{i}", slope_on))
            if built[-1].penalty is not None:
                penalty += built[-1].penalty
        for j in range(n_quads):
            built.append(self._build_quad(nlp, f"q{j}"))
            penalty += built[-1].extra
        pair_parts, band_penalty = self._build_band(nlp, [b.traj[:2, :] for b in built[:n_bipeds]])
        penalty += band_penalty
        lateral = [b.extra for b in built[:n_bipeds]]

        layout = nlp.finalize()  # indices are known from here on
        self.slots: list[Slot] = []
        term_exprs: list[ca.SX] = []
        self.term_names: list[tuple[int, str]] = []
        for s, b in enumerate(built):
            self.slots.append(
                Slot(
                    b.kind,
                    {name: v.idx for name, v in b.w.items()},
                    {name: r.idx for name, r in b.g.items()},
                    b.params["p_x0"],
                    b.params["p_target"],
                    b.params["p_extra"],
                    b.params.get("p_bearing"),
                    b.params.get("p_no_go"),
                )
            )
            for name, expr in b.terms.items():
                self.term_names.append((s, name))
                term_exprs.append(expr)
        self.pairs = [
            PairSlot(a, b, {n: v.idx for n, v in wv.items()}, {n: r.idx for n, r in gr.items()})
            for (a, b, wv, gr) in pair_parts
        ]
        objective = sum(term_exprs, ca.SX(0)) + penalty
        self.nlp = {"x": layout.w, "p": layout.p, "f": objective, "g": layout.g}
        # A Function, not the dict: nlpsol keeps the derivatives it generates in the Function's
        # cache, so the next solver of this layout skips that work (measured on a 2-biped
        # block: 0.17 -> 0.12 s).
        self.nlp_fn = ca.Function("nlp", [layout.w, layout.p], [objective, layout.g],
                                  ["x", "p"], ["f", "g"])
        self.lbw, self.ubw = layout.lbw, layout.ubw
        self.lbg, self.ubg = layout.lbg, layout.ubg
        for bound in (self.lbw, self.ubw, self.lbg, self.ubg):
            bound.flags.writeable = False  # shared by every block of the layout
        self.n_w, self.n_p, self.n_g = layout.w.shape[0], nlp.n_p, layout.g.shape[0]
        self.stage_nx, self.stage_nu, self.stage_ng = layout.nx, layout.nu, layout.ng
        lateral_all = ca.vertcat(*lateral) if lateral else ca.SX.zeros(0)
        self.terms_fn = ca.Function(
            "terms", [layout.w, layout.p], [ca.vertcat(*term_exprs), objective, lateral_all]
        )

    @functools.cached_property
    def nlp_text(self) -> str:
        """The NLP function serialized: what a compiled solver of it is keyed by and built
        from (`sar_viz.planner.mpc.compiled`)."""
        text: str = self.nlp_fn.serialize()
        return text

    @classmethod
    def cached(cls, n_bipeds: int, n_quads: int, models: BlockModels) -> BlockLayout:
        """The layout of this shape and models, built here on first use."""
        key = (n_bipeds, n_quads, (models.cfg, models.biped, models.quad, models.no_go))
        layout = _LAYOUTS.pop(key, None)
        if layout is None:
            layout = cls(n_bipeds, n_quads, models)
        _LAYOUTS[key] = layout  # the newest last
        while len(_LAYOUTS) > MAX_LAYOUTS:
            del _LAYOUTS[next(iter(_LAYOUTS))]
        return layout

    # -- decision variables, parameters, objective, dynamics -------------------------------------
    def _build_biped(self, nlp: _StagewiseBuilder, name: str, slope_on: ca.SX) -> _Built:
        """LIP dynamics (paper Eq. 1), bounds (SPEC section 2), target/input/lateral-slope cost."""
        bc, cfg, n = self.models.biped, self.models.cfg, self.horizon
        inf, dth = np.inf, math.radians(bc.dtheta_max_deg)
        # decision variables: states 1..N (v bounded: from any v0 in bounds one step can
        # always return v into them, so the bound stays hard), inputs 0..N-1
        xs, vx = nlp.variable(
            f"{name}_x", BIPED_NX,
            [-inf, -inf, -inf, bc.v_min_mps, -inf], [inf, inf, inf, bc.v_max_mps, inf],
            first_stage=1, role="x",
        )
        us, vu = nlp.variable(
            f"{name}_u", BIPED_NU, [bc.foot_min_m, -dth], [bc.foot_max_m, dth],
            first_stage=0, role="u",
        )
        # parameters: measured state, target, terrain window (origin + polynomial coefficients)
        x0, px0 = nlp.parameter(f"{name}_x0", BIPED_NX)
        target, ptarget = nlp.parameter(f"{name}_target", 2)
        nc = fit_matrix(cfg.window_cells).shape[0]
        origin, porigin = nlp.parameter(f"{name}_origin", 2)
        coef_x, pcx = nlp.parameter(f"{name}_cx", nc, nc)
        coef_y, pcy = nlp.parameter(f"{name}_cy", nc, nc)
        bearing, pbearing = nlp.parameter(f"{name}_bearing", 3)
        half = cfg.window_half_m
        traj = ca.horzcat(x0, xs)
        # terrain gradient at steps 0..N, rotated into the robot frame (paper Eq. 11)
        slopes: list[tuple[ca.SX, ca.SX]] = []
        for q in range(n + 1):
            gx, gy = window_gradient_sx(traj[0, q], traj[1, q], origin, coef_x, coef_y, half)
            slopes.append(cast(tuple[ca.SX, ca.SX], local_slopes(gx, gy, traj[4, q])))
        dynamics = []
        for q in range(n):
            nxt = cast(ca.SX, lip_step(traj[:, q], us[:, q], slopes[q][0], bc, cfg.step_s))
            dynamics.append([(traj[j, q + 1] - nxt[j], 0.0, 0.0) for j in range(BIPED_NX)])
        dyn = nlp.constrain_steps(dynamics, first_stage=0, role="dyn")
        lat = ca.vertcat(*(slopes[q][1] for q in range(1, n + 1)))
        terms = {
            "target": cfg.target_weight * ca.sumsqr(xs[:2, :] - ca.repmat(target, 1, n)),
            "input": cfg.input_weight * ca.sumsqr(us),
            "slope": slope_on * cfg.slope_weight * ca.sumsqr(lat),  # the paper's slope term
            # Not in the paper: a half turn takes 12 steps at 15 deg a step, more than the
            # horizon, so with the distance cost alone a biped facing away from its target walks
            # backwards at v_min (and a carrying partner is held to that pace by the band); a
            # warm start from such a plan is a local minimum IPOPT does not leave. Per step
            # |d|^2 (1 - cos(heading error)), d = target - position: scaled like the distance
            # cost it competes with, and zero within reach of the target.
            "heading": cfg.heading_weight * bearing[2] * ca.sum2(
                1.0 - (ca.cos(xs[4, :]) * bearing[0] + ca.sin(xs[4, :]) * bearing[1])
            ),
        }
        params = {"p_x0": px0, "p_target": ptarget,
                  "p_extra": np.concatenate([porigin, pcx, pcy]), "p_bearing": pbearing}
        if not self.models.no_go:
            return _Built("biped", {"x": vx, "u": vu}, {"dyn": dyn}, params, terms, traj, lat)
        # no-go areas: per step k one half-plane n . p_k >= d (parameters, from the nearest
        # no-go boundary to the predicted step), soft with the band's exact penalty
        planes, pplanes = nlp.parameter(f"{name}_no_go", 3, n)
        slack, vs = nlp.variable(f"{name}_no_go_slack", 1, 0.0, np.inf, first_stage=1, role="u")
        rows = [[(planes[0, q] * xs[0, q] + planes[1, q] * xs[1, q] - planes[2, q] + slack[q],
                  0.0, np.inf)] for q in range(n)]
        grp = nlp.constrain_steps(rows, first_stage=1, role="path")
        params["p_no_go"] = pplanes
        cost = BAND_PENALTY * ca.sum2(slack) + SLACK_QUADRATIC * ca.sumsqr(slack)
        return _Built("biped", {"x": vx, "u": vu, "no_go_slack": vs}, {"dyn": dyn, "no_go": grp},
                      params, terms, traj, lat, cost)

    def _build_quad(self, nlp: _StagewiseBuilder, name: str) -> _Built:
        """Exact-ZOH linear dynamics, tilt/thrust bounds, soft speed disc, target + altitude."""
        m = self.models
        qc, cfg, n = m.quad, m.cfg, self.horizon
        tilt = qc.tilt_max_rad
        xs, vx = nlp.variable(f"{name}_x", QUAD_NX, -np.inf, np.inf, first_stage=1, role="x")
        us, vu = nlp.variable(
            f"{name}_u", QUAD_NU, [-tilt, -tilt, 0.0], [tilt, tilt, 2.0 * m.u_hover[2]],
            first_stage=0, role="u",
        )
        # the plant (nonlinear) drifts from the linear prediction: the speed bound is soft
        slack, vs = nlp.variable(f"{name}_speed_slack", 1, 0.0, np.inf, first_stage=1, role="u")
        x0, px0 = nlp.parameter(f"{name}_x0", QUAD_NX)
        target, ptarget = nlp.parameter(f"{name}_target", 2)
        ground, pground = nlp.parameter(f"{name}_ground", 1)
        traj = ca.horzcat(x0, xs)
        dynamics, speed = [], []
        for q in range(n):
            nxt = cast(ca.SX, quad_step_linear(traj[:, q], us[:, q], m.a_d, m.b_d, m.c_d))
            dynamics.append([(traj[j, q + 1] - nxt[j], 0.0, 0.0) for j in range(QUAD_NX)])
            # horizontal speed at step q+1 inside a disc (not a box: no sqrt(2) on the diagonal)
            speed.append([(xs[3, q] ** 2 + xs[4, q] ** 2 - slack[q], -np.inf, qc.v_max_mps**2)])
        dyn = nlp.constrain_steps(dynamics, first_stage=0, role="dyn")
        spd = nlp.constrain_steps(speed, first_stage=1, role="path")
        z_ref = ground + qc.cruise_altitude_m
        hover = ca.repmat(ca.DM(m.u_hover), 1, n)
        terms = {
            "target": cfg.target_weight
            * (ca.sumsqr(xs[:2, :] - ca.repmat(target, 1, n)) + ca.sumsqr(xs[2, :] - z_ref)),
            "input": cfg.input_weight * ca.sumsqr(us - hover),
        }
        slack_cost = BAND_PENALTY * ca.sum2(slack) + SLACK_QUADRATIC * ca.sumsqr(slack)
        params = {"p_x0": px0, "p_target": ptarget, "p_extra": pground}
        return _Built("quadrotor", {"x": vx, "u": vu, "slack": vs}, {"dyn": dyn, "speed": spd},
                      params, terms, traj, slack_cost)

    def _build_band(
        self, nlp: _StagewiseBuilder, positions: list[ca.SX]
    ) -> tuple[list[tuple[int, int, dict[str, _Var], dict[str, _Rows]]], ca.SX]:
        """Biped-pair distance band d_l - eps <= d <= d_u + eps (paper Sec. VI), soft.

        The upper bound is switched per tick through ubg (inf unless the pair carries a
        subject): a solver argument, so switching it rebuilds nothing.

        One slack per pair and step serves both bounds: d^2 + s >= (d_l - eps)^2 and
        d^2 - s <= (d_u + eps)^2. The band is wider than zero, so at most one bound can be
        violated and the least s is that bound's violation; the penalty of a trajectory is the
        one two slacks (one per bound) give, and so are the solutions. What it saves is the
        solver's work: the slacks are controls of FATROP's stages, and ten bipeds have 45
        pairs, so one slack instead of two takes their stage from 110 controls to 65 and
        FATROP's own work per iteration to less than half (28 -> 12 ms in the virtual machine,
        43 -> 19 ms compiled on a busy host: studies/speed26/band_slacks.py).
        """
        cfg, penalty = self.models.cfg, ca.SX(0)
        lower2 = (cfg.d_lower_m - cfg.eps_m) ** 2
        parts = []
        for a in range(len(positions)):
            for b in range(a + 1, len(positions)):
                s, v = nlp.variable(f"band{a}_{b}_slack", 1, 0.0, np.inf, 1, "u")
                rows = []
                for q in range(self.horizon):
                    d2 = ca.sumsqr(positions[a][:, q + 1] - positions[b][:, q + 1])
                    rows.append([(d2 + s[q], lower2, np.inf), (d2 - s[q], -np.inf, np.inf)])
                band = nlp.constrain_steps(rows, first_stage=1, role="path")
                parts.append((a, b, {"slack": v}, {"band": band}))
                penalty += BAND_PENALTY * ca.sum2(s) + SLACK_QUADRATIC * ca.sumsqr(s)
        return parts, penalty


# ---------------------------------------------------------------------------------------------
# numpy twins: cold-start guesses and fallback plans (no solver)
# ---------------------------------------------------------------------------------------------


class BlockNLP:
    """The NLP of one block shape: `n_bipeds` biped slots, then `n_quads` quadrotor slots."""

    def __init__(
        self,
        n_bipeds: int,
        n_quads: int,
        models: BlockModels,
        solver: str,
        solver_options: Mapping[str, object] | None = None,
    ):
        """Build the NLP and its solver (`solver` one of `SOLVERS`; `solver_options` update
        `default_solver_options`, FATROP's own under the key `fatrop`).

        The symbolic NLP (its layout, objective, rows and the terms' function) is taken from
        this process's `_LAYOUTS` when a block of this shape and these models was built before:
        it is a pure function of them. The solver is always new: FATROP carries state from one
        solve to the next (`sar_viz.planner.mpc.pool`), so a fresh solver state is what makes
        a reset or a new mission start like the first one (`renew` gives one to a built
        solver)."""
        t0 = time.perf_counter()
        self.n_bipeds, self.n_quads = n_bipeds, n_quads
        self.models = models
        self.horizon = models.cfg.horizon
        self.solver_name = solver
        layout = BlockLayout.cached(n_bipeds, n_quads, models)
        self.p_slope_on = layout.p_slope_on
        self.slots, self.pairs, self.term_names = layout.slots, layout.pairs, layout.term_names
        self.nlp, self._layout = layout.nlp, layout
        self.lbw, self.ubw = layout.lbw, layout.ubw
        self.lbg, self.ubg = layout.lbg, layout.ubg
        self.n_w, self.n_p, self.n_g = layout.n_w, layout.n_p, layout.n_g
        self.stage_nx, self.stage_nu = layout.stage_nx, layout.stage_nu
        self.stage_ng = layout.stage_ng
        self.terms_fn = layout.terms_fn
        self.terms_call = BufferedCall(layout.terms_fn)
        """`terms_fn` on numpy arrays; this block's own buffer (a layout is shared by the
        missions of a process, which may step in different threads)."""
        self.solver = self._make_solver(solver, solver_options or {})
        self._call = BufferedCall(self.solver, work_per_call=True)
        """The solver on numpy arrays, its state carried from call to call as CasADi's own
        call carries it (`sar_viz.planner.mpc.buffered`)."""
        self.build_ms = (time.perf_counter() - t0) * 1e3

    def renew(self) -> bool:
        """Give the solver a fresh state, as a newly built solver has, without building it
        again (~0.2 s saved per shape and reset): the memory object that holds its state
        (FATROP's among it) is kept taken, and the next solve starts in a new one
        (`BufferedCall.hold`). False once `MAX_RENEWALS` are held, or when this solver runs
        in the virtual machine and its compiled twin has reached the cache since: build a new
        `BlockNLP` then (dropping this one frees the held memories)."""
        if self._call.held >= MAX_RENEWALS:
            return False
        if not self.compiled and self._may_compile() and compiled_mod.COMPILED.cached(
                self._plugin, self._layout.nlp_text, self._opts):
            return False  # compiled since this was built: a new BlockNLP loads it
        self._call.hold()
        return True

    def _may_compile(self) -> bool:
        return (compiled_mod.policy() != "off"
                and self.n_bipeds <= compiled_mod.MAX_COMPILED_BIPEDS)

    # -- solver ---------------------------------------------------------------------------------
    def _make_solver(self, solver: str, overrides: Mapping[str, object]) -> ca.Function:
        """The compiled solver from this machine's cache if there is one (the same iterates,
        3-5x faster: `sar_viz.planner.mpc.compiled`), else one in CasADi's virtual machine."""
        opts = default_solver_options(solver, self.models.cfg)
        if solver == "fatrop":
            opts.update(N=self.horizon, nx=self.stage_nx, nu=self.stage_nu, ng=self.stage_ng)
            fat = {**opts["fatrop"], **dict(_as_dict(overrides.get("fatrop", {})))}
            opts.update({k: v for k, v in overrides.items() if k != "fatrop"})
            opts["fatrop"] = fat
            plugin = "fatrop"
        else:
            opts.update(overrides)
            plugin = "ipopt" if solver == "ipopt" else "sqpmethod"
        compiled = None
        self._plugin, self._opts = plugin, opts
        # checked here too so that with the cache off the NLP is not even serialized
        if self._may_compile():
            compiled = compiled_mod.COMPILED.solver(plugin, self._layout.nlp_text, opts)
        self.compiled = compiled is not None
        """The solver is the compiled one."""
        if compiled is not None:
            return compiled
        return ca.nlpsol("block_mpc", plugin, self._layout.nlp_fn, opts)

    def solve(
        self,
        w0: np.ndarray,
        lam_x0: np.ndarray,
        lam_g0: np.ndarray,
        p: np.ndarray,
        ubg: np.ndarray,
    ) -> SimpleNamespace:
        """One call of the solver; raises RuntimeError as casadi does (e.g. NaN evaluations).

        Through a `BufferedCall`: the arrays are the solver's inputs and outputs in place, with
        no conversion to and from CasADi's DM (the same numbers, the same plans)."""
        call = self._call
        # nlpsol's inputs x0 p lbx ubx lbg ubg lam_x0 lam_g0; outputs x f g lam_x lam_g lam_p
        w, _, g, lam_x, lam_g, _ = call(w0, p, self.lbw, self.ubw, self.lbg, ubg, lam_x0, lam_g0)
        try:
            stats = call.stats()
        except RuntimeError:  # sqpmethod (3.8) cannot report a status its QP solver lacks
            stats = {"return_status": "unknown (no solver status)", "success": False}
        status = str(stats.get("return_status", "unknown"))
        if self.solver_name == "fatrop":  # FATROP reports its integer return flag
            status = _FATROP_STATUS.get(status, f"fatrop_return_{status}")
        return SimpleNamespace(
            w=w,
            g=g,
            lam_x=lam_x,
            lam_g=lam_g,
            status=status,
            iterations=int(stats.get("iter_count", 0)),
            converged=status in OK_STATUSES or bool(stats.get("success", False)),
            at_max_iter=status in MAX_ITER_STATUSES,
        )

def row_violation(nlp: BlockNLP, g: np.ndarray, ubg: np.ndarray) -> float:
    """Largest violation of the block's rows (same units as the rows)."""
    return max(float(np.max(nlp.lbg - g, initial=0.0)), float(np.max(g - ubg, initial=0.0)))


def simulate_biped(
    x0: np.ndarray,
    inputs: np.ndarray,
    gradient: Callable[[np.ndarray], np.ndarray],
    models: BlockModels,
) -> np.ndarray:
    """States 1..N of `inputs` from x0 through the LIP twin; `gradient(xy) -> (gx, gy)`."""
    xs, x = [], x0
    for u in inputs:
        gx, gy = gradient(x[:2])
        sag, _ = local_slopes(gx, gy, x[4])
        x = np.asarray(lip_step(x, u, sag, models.biped, models.cfg.step_s))
        xs.append(x)
    return np.array(xs)


def simulate_quad(x0: np.ndarray, inputs: np.ndarray, models: BlockModels) -> np.ndarray:
    """States 1..N of `inputs` from x0 through the linear quadrotor model of the NLP."""
    xs, x = [], x0
    for u in inputs:
        x = np.asarray(quad_step_linear(x, u, models.a_d, models.b_d, models.c_d))
        xs.append(x)
    return np.array(xs)


def _as_dict(value: object) -> dict[str, Any]:
    if not isinstance(value, Mapping):
        raise ValueError(f"solver_options['fatrop']: expected a dict of options, got {value!r}")
    return dict(value)
