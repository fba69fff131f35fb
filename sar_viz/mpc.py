"""The team MPC (paper Sec. VI, SPEC section 7): one NLP for every biped and quadrotor.

Built once from a `Scenario`; every tick `solve()` only changes numbers (initial states, targets,
terrain windows, quadrotor ground heights, which biped pairs carry a subject, the slope switch),
never the problem, so nothing is rebuilt or recompiled while the mission runs.

Terrain enters through a local window per biped (`SlopeWindow`): the GP-mean gradient sampled on
a k x k grid centred on the biped. The MPC fits the samples with a least-squares tensor
Chebyshev polynomial (smooth, so IPOPT's exact Hessian is continuous, and cheap) and evaluates
it at the planned steps with the coefficients as NLP *parameters*. The cost of an IPOPT
iteration therefore depends on k and the degree, not on the number n of terrain data behind the
GP; the O(k^2 n) gradient evaluations happen once a tick, outside the solver, in the mission.

Layout (labelled like casadi's race_car example): decision variables, objective, dynamics,
path constraints, initial values, solve, fallbacks.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import SimpleNamespace

import casadi as ca
import numpy as np
import scipy.linalg

from sar_viz.config import BipedConfig, MPCConfig, QuadrotorConfig, Scenario
from sar_viz.models import (
    BIPED_NU,
    BIPED_NX,
    QUAD_NU,
    QUAD_NX,
    lip_coefficients,
    lip_step,
    lip_stop_foot_m,
    local_slopes,
    quad_discretize,
    quad_hover_input,
    quad_step_linear,
)

BAND_PENALTY = 1e4
"""L1 weight of the distance-band and quadrotor-speed slacks: an exact penalty (larger than any
multiplier the band takes in practice), so a feasible instance solves as if the bounds were hard
and an infeasible start (bipeds too close) gives the fastest recovery instead of a failure."""
SLACK_QUADRATIC = 1e2
"""Small quadratic slack weight: keeps the slack's curvature positive for IPOPT."""
FEASIBILITY_TOL = 1e-4
"""Largest constraint violation of an accepted iterate (same units as the constraints)."""
VIOLATION_TOL_M = 1e-3
"""A band or state bound exceeded by more than this (after slack) marks a plan infeasible."""
COLD_START_RESUMES = 2
"""A cold start that hits max_iter is resumed from its iterate up to this many times."""
CONSISTENCY_TOL_M = 0.3
"""A previous plan is reused as a fallback only if its step 1 is this close to the new state."""
_IPOPT_OK = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}


# ---------------------------------------------------------------------------------------------
# Terrain window: the GP-mean gradient on a local grid, and its window polynomial
# ---------------------------------------------------------------------------------------------


def window_spacing_m(cfg: MPCConfig) -> float:
    """Grid spacing of a terrain window [m]."""
    return 2.0 * cfg.window_half_m / (cfg.window_cells - 1)


def window_points(center_xy: tuple[float, float] | np.ndarray, cfg: MPCConfig) -> np.ndarray:
    """The (k*k, 2) points at which the mission evaluates the GP-mean gradient for a window.

    Row `i * k + j` is the point (x0 + i h, y0 + j h), (x0, y0) = center - window_half_m.
    """
    k, h = cfg.window_cells, window_spacing_m(cfg)
    origin = np.asarray(center_xy, dtype=float) - cfg.window_half_m
    ii, jj = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    return origin + h * np.stack([ii.ravel(), jj.ravel()], axis=-1)


@dataclass(frozen=True)
class SlopeWindow:
    """Terrain-mean gradient on a k x k grid: gx[i, j], gy[i, j] at origin + h (i, j)."""

    origin_xy: tuple[float, float]
    """Lower-left grid point [m]."""
    spacing_m: float
    """Grid spacing h [m]."""
    gx: np.ndarray
    """d elevation / dx at the grid points, shape (k, k) [m/m]."""
    gy: np.ndarray
    """d elevation / dy at the grid points, shape (k, k) [m/m]."""

    @classmethod
    def from_gradients(
        cls, center_xy: tuple[float, float] | np.ndarray, cfg: MPCConfig, gradients: np.ndarray
    ) -> SlopeWindow:
        """Window from gradients (k*k, 2) evaluated at `window_points(center_xy, cfg)`."""
        k = cfg.window_cells
        g = np.asarray(gradients, dtype=float).reshape(k, k, 2)
        origin = np.asarray(center_xy, dtype=float) - cfg.window_half_m
        return cls(
            (float(origin[0]), float(origin[1])), window_spacing_m(cfg), g[..., 0], g[..., 1]
        )

    @classmethod
    def flat(cls, center_xy: tuple[float, float] | np.ndarray, cfg: MPCConfig) -> SlopeWindow:
        """A window of level ground (no terrain information)."""
        return cls.from_gradients(center_xy, cfg, np.zeros((cfg.window_cells**2, 2)))

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """Coefficients (d+1, d+1) of the window polynomials fitted to gx and gy."""
        a = _fit_matrix(self.gx.shape[0])
        return a @ self.gx @ a.T, a @ self.gy @ a.T

    def gradient(self, xy: np.ndarray) -> np.ndarray:
        """The slope field the MPC sees, evaluated in numpy at points (..., 2): (..., 2)."""
        cx, cy = self.coefficients()
        xy = np.asarray(xy, dtype=float)
        half = 0.5 * self.spacing_m * (self.gx.shape[0] - 1)
        bx, by = _basis(xy[..., 0], xy[..., 1], self.origin_xy, half, cx.shape[0] - 1, _NP)
        gx = np.einsum("...m,mn,...n->...", bx, cx, by)
        gy = np.einsum("...m,mn,...n->...", bx, cy, by)
        return np.stack([gx, gy], axis=-1)


WINDOW_DEGREE = 8
"""Degree per axis of the window polynomial. Fitted by least squares to the k x k samples, a
degree-8 tensor Chebyshev series reproduces a GP-mean gradient of lengthscale 1.75 m to 0.05 %
over the 5 m window (a cubic B-spline through the samples: 0.7 %), at 81 instead of 169
coefficients and with no piecewise branches, so IPOPT's exact Hessian is smooth and cheap. It
low-passes features much shorter than the window (lengthscale < ~1 m), which for a slope cost
is benign."""

_NP = SimpleNamespace(fmax=np.maximum, fmin=np.minimum, stack=lambda p: np.stack(p, axis=-1))
_CA = SimpleNamespace(fmax=ca.fmax, fmin=ca.fmin, stack=lambda p: ca.horzcat(*p))


def _chebyshev(u: object, degree: int, ops: SimpleNamespace) -> object:
    """T_0(u) .. T_degree(u) by the three-term recurrence (stable on [-1, 1])."""
    t = [u * 0.0 + 1.0, u]
    for _ in range(degree - 1):
        t.append(2.0 * u * t[-1] - t[-2])
    return ops.stack(t[: degree + 1])


def _basis(
    x: object, y: object, origin: object, half_m: float, degree: int, ops: SimpleNamespace
) -> tuple[object, object]:
    """Basis values per axis at (x, y); positions outside the window clamp to its edge."""

    def axis(p: object, o: object) -> object:
        return _chebyshev(ops.fmin(ops.fmax((p - o) / half_m - 1.0, -1.0), 1.0), degree, ops)

    return axis(x, origin[0]), axis(y, origin[1])


@functools.cache
def _fit_matrix(k: int) -> np.ndarray:
    """(d+1, k) least-squares map from k equispaced samples on [-1, 1] to Chebyshev coefficients.

    The 2-D fit of a tensor grid separates: C = A G A^T.
    """
    degree = min(WINDOW_DEGREE, k - 1)
    vander = np.polynomial.chebyshev.chebvander(np.linspace(-1.0, 1.0, k), degree)
    return np.linalg.pinv(vander)


# ---------------------------------------------------------------------------------------------
# Plan: what one tick returns
# ---------------------------------------------------------------------------------------------


@dataclass
class Plan:
    """The team's plan for the horizon, and how it was obtained."""

    states: dict[str, np.ndarray]
    """Predicted states per robot, shape (N + 1, nx); row 0 is the measured state."""
    inputs: dict[str, np.ndarray]
    """Planned inputs per robot, shape (N, nu); row 0 is what to apply now."""
    costs: dict[str, dict[str, float]]
    """Cost terms per robot: `target`, `input` and (bipeds) `slope` (weighted as in the cost)."""
    lateral_slope: dict[str, np.ndarray]
    """Bipeds: lateral terrain slope of the window polynomial at planned steps 1..N [m/m]."""
    status: str
    """Solver return status, or why the solver was not used."""
    ok: bool
    """True when the solver produced this plan (converged, or stopped at `max_iter` with a
    feasible iterate)."""
    fallback: str | None
    """None (solver plan), `shifted` (previous plan, shifted one step) or `stop` (safe stop)."""
    feasible: bool
    """Distance band and state bounds hold over the horizon (within `VIOLATION_TOL_M`)."""
    band_violation_m: float
    """Largest violation of a biped-pair distance band over the horizon [m] (0 if none)."""
    iterations: int
    """Solver iterations."""
    solve_ms: float
    """Wall time of `solve()` [ms]."""
    total_cost: float = math.nan
    """Objective value of the plan (all terms and penalties)."""
    violations: tuple[str, ...] = field(default_factory=tuple)
    """What is violated, e.g. `band_lower:biped_0|biped_1`."""

    def first_input(self, robot_id: str) -> np.ndarray:
        """The input to apply this tick."""
        return self.inputs[robot_id][0]


# ---------------------------------------------------------------------------------------------
# The MPC
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Robot:
    """Where one robot lives in the NLP: indices into w (decision vector) and p (parameters)."""

    id: str
    kind: str
    x: np.ndarray
    """(N, nx) indices of the states at steps 1..N."""
    u: np.ndarray
    """(N, nu) indices of the inputs at steps 0..N-1."""
    p_x0: np.ndarray
    p_target: np.ndarray
    p_extra: np.ndarray
    """Biped: window origin and polynomial coefficients; quadrotor: ground height."""
    speed_slack: np.ndarray | None = None
    """Quadrotor: (N, 1) indices of the speed-bound slack."""
    p_bearing: np.ndarray | None = None
    """Biped: unit vector from the measured position to the target and the squared distance
    (both 0 within reach of it)."""


class _NLPBuilder:
    """Collects SX variables, parameters and constraints with their bounds and indices.

    Everything created per step (shape (rows, N)) is remembered, so that warm starts can shift
    primal and dual values by one step without knowing what they are.
    """

    def __init__(self, horizon: int):
        self.horizon = horizon
        self.w: list[ca.SX] = []
        self.p: list[ca.SX] = []
        self.g: list[ca.SX] = []
        self.lbw: list[np.ndarray] = []
        self.ubw: list[np.ndarray] = []
        self.lbg: list[float] = []
        self.ubg: list[float] = []
        self.per_step_w: list[np.ndarray] = []
        self.per_step_g: list[np.ndarray] = []
        self.n_w = self.n_p = 0

    def variable(self, name: str, rows: int, lo: object, hi: object) -> tuple[ca.SX, np.ndarray]:
        """A (rows, N) variable with bounds per row; returns it and its (N, rows) indices."""
        sym = ca.SX.sym(name, rows, self.horizon)
        self.w.append(ca.vec(sym))
        self.lbw.append(np.broadcast_to(np.asarray(lo, dtype=float), (self.horizon, rows)).ravel())
        self.ubw.append(np.broadcast_to(np.asarray(hi, dtype=float), (self.horizon, rows)).ravel())
        idx = self.n_w + np.arange(rows * self.horizon).reshape(self.horizon, rows)
        self.n_w += rows * self.horizon
        self.per_step_w.append(idx)
        return sym, idx

    def parameter(self, name: str, rows: int, cols: int = 1) -> tuple[ca.SX, np.ndarray]:
        """A (rows, cols) parameter; its indices in row-major order of the symbol."""
        sym = ca.SX.sym(name, rows, cols)
        self.p.append(ca.vec(sym))
        idx = self.n_p + np.arange(rows * cols).reshape(cols, rows).T  # ca.vec is column-major
        self.n_p += rows * cols
        return sym, idx.ravel()

    def constrain_steps(self, rows: list[list[tuple[ca.SX, float, float]]]) -> np.ndarray:
        """Per-step constraints lo <= expr <= hi, rows[q] for step q; returns (N, m) indices."""
        start = len(self.g)
        for row in rows:
            for expr, lo, hi in row:
                self.g.append(expr)
                self.lbg.append(lo)
                self.ubg.append(hi)
        idx = np.arange(start, len(self.g)).reshape(self.horizon, -1)
        self.per_step_g.append(idx)
        return idx


def _default_solver_options(cfg: MPCConfig) -> dict:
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


class TeamMPC:
    """One NLP for the whole team over horizon N (paper Sec. VI), built once."""

    def __init__(self, scenario: Scenario, solver_options: Mapping[str, object] | None = None):
        """`solver_options` update the nlpsol/IPOPT options (e.g. a tight reference solve)."""
        t0 = time.perf_counter()
        self.scenario = scenario
        self.cfg: MPCConfig = scenario.mpc
        self.biped: BipedConfig = scenario.biped
        self.quad: QuadrotorConfig = scenario.quadrotor
        self.horizon = self.cfg.horizon
        self.step_s = self.cfg.step_s
        self.biped_ids = tuple(r.id for r in scenario.robots_of("biped"))
        self.quad_ids = tuple(r.id for r in scenario.robots_of("quadrotor"))
        self.pairs = tuple(
            (a, b) for i, a in enumerate(self.biped_ids) for b in self.biped_ids[i + 1 :]
        )
        self.a_d, self.b_d, self.c_d = quad_discretize(self.quad, self.step_s)
        self.u_hover = quad_hover_input(self.quad)
        self._hold_gain = _hover_lqr_gain(self.a_d, self.b_d)
        self._build()
        opts = {**_default_solver_options(self.cfg), **(solver_options or {})}
        self._solver = ca.nlpsol("team_mpc", "ipopt", self._nlp, opts)
        self._warm: SimpleNamespace | None = None  # last solver iterate: the next warm start
        self._executing: np.ndarray | None = None  # decision vector of the last plan returned
        self.build_ms = (time.perf_counter() - t0) * 1e3

    # -- decision variables, parameters, objective, constraints ---------------------------------
    def _build(self) -> None:
        nlp = _NLPBuilder(self.horizon)
        slope_on, self._p_slope_on = nlp.parameter("slope_on", 1)
        self._robots: dict[str, _Robot] = {}
        positions: dict[str, ca.SX] = {}
        terms: dict[tuple[str, str], ca.SX] = {}
        lateral: list[ca.SX] = []
        penalty = ca.SX(0)
        for rid in self.biped_ids:
            robot, traj, robot_terms, lat = self._build_biped(nlp, rid, slope_on)
            self._robots[rid], positions[rid] = robot, traj[:2, :]
            terms.update({(rid, name): value for name, value in robot_terms.items()})
            lateral.append(lat)
        for rid in self.quad_ids:
            robot, traj, robot_terms, slack_cost = self._build_quad(nlp, rid)
            self._robots[rid], positions[rid] = robot, traj[:2, :]
            terms.update({(rid, name): value for name, value in robot_terms.items()})
            penalty += slack_cost
        penalty += self._build_band(nlp, positions)

        w, p, g = ca.vertcat(*nlp.w), ca.vertcat(*nlp.p), ca.vertcat(*nlp.g)
        objective = sum(terms.values(), ca.SX(0)) + penalty
        self._nlp = {"x": w, "p": p, "f": objective, "g": g}
        self._term_names = list(terms)
        lateral_all = ca.vertcat(*lateral) if lateral else ca.SX.zeros(0)
        self._terms_fn = ca.Function(
            "terms", [w, p], [ca.vertcat(*terms.values()), objective, lateral_all]
        )
        self._lbw, self._ubw = np.concatenate(nlp.lbw), np.concatenate(nlp.ubw)
        self._lbg, self._ubg = np.array(nlp.lbg), np.array(nlp.ubg)
        self.n_w, self.n_p, self.n_g = nlp.n_w, nlp.n_p, len(nlp.g)
        # warm start: every per-step quantity moves one step earlier, the last one repeats
        later = np.minimum(np.arange(self.horizon) + 1, self.horizon - 1)
        self._shift_w, self._shift_g = np.arange(self.n_w), np.arange(self.n_g)
        for idx in nlp.per_step_w:
            self._shift_w[idx] = idx[later]
        for idx in nlp.per_step_g:
            self._shift_g[idx] = idx[later]

    def _build_biped(
        self, nlp: _NLPBuilder, rid: str, slope_on: ca.SX
    ) -> tuple[_Robot, ca.SX, dict[str, ca.SX], ca.SX]:
        """LIP dynamics (paper Eq. 1), bounds (SPEC section 2), target/input/lateral-slope cost."""
        bc, cfg, n = self.biped, self.cfg, self.horizon
        inf, dth = np.inf, math.radians(bc.dtheta_max_deg)
        # decision variables: states 1..N (v bounded: from any v0 in bounds one step can
        # always return v into them, so the bound stays hard), inputs 0..N-1
        xs, ix = nlp.variable(
            f"{rid}_x",
            BIPED_NX,
            [-inf, -inf, -inf, bc.v_min_mps, -inf],
            [inf, inf, inf, bc.v_max_mps, inf],
        )
        us, iu = nlp.variable(f"{rid}_u", BIPED_NU, [bc.foot_min_m, -dth], [bc.foot_max_m, dth])
        # parameters: measured state, target, terrain window (origin + polynomial coefficients)
        x0, px0 = nlp.parameter(f"{rid}_x0", BIPED_NX)
        target, ptarget = nlp.parameter(f"{rid}_target", 2)
        nc = _fit_matrix(cfg.window_cells).shape[0]
        origin, porigin = nlp.parameter(f"{rid}_origin", 2)
        coef_x, pcx = nlp.parameter(f"{rid}_cx", nc, nc)
        coef_y, pcy = nlp.parameter(f"{rid}_cy", nc, nc)
        bearing, pbearing = nlp.parameter(f"{rid}_bearing", 3)
        half = cfg.window_half_m
        traj = ca.horzcat(x0, xs)
        # terrain gradient at steps 0..N, rotated into the robot frame (paper Eq. 11)
        slopes = []
        for q in range(n + 1):
            gx, gy = _window_gradient(traj[0, q], traj[1, q], origin, coef_x, coef_y, half)
            slopes.append(local_slopes(gx, gy, traj[4, q]))
        dynamics = []
        for q in range(n):
            nxt = lip_step(traj[:, q], us[:, q], slopes[q][0], bc, self.step_s)
            dynamics.append([(traj[j, q + 1] - nxt[j], 0.0, 0.0) for j in range(BIPED_NX)])
        nlp.constrain_steps(dynamics)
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
        robot = _Robot(rid, "biped", ix, iu, px0, ptarget, np.concatenate([porigin, pcx, pcy]),
                       p_bearing=pbearing)
        return robot, traj, terms, lat

    def _build_quad(
        self, nlp: _NLPBuilder, rid: str
    ) -> tuple[_Robot, ca.SX, dict[str, ca.SX], ca.SX]:
        """Exact-ZOH linear dynamics, tilt/thrust bounds, soft speed disc, target + altitude."""
        qc, cfg, n = self.quad, self.cfg, self.horizon
        tilt = qc.tilt_max_rad
        xs, ix = nlp.variable(f"{rid}_x", QUAD_NX, -np.inf, np.inf)
        us, iu = nlp.variable(
            f"{rid}_u", QUAD_NU, [-tilt, -tilt, 0.0], [tilt, tilt, 2.0 * self.u_hover[2]]
        )
        # the plant (nonlinear) drifts from the linear prediction: the speed bound is soft
        slack, islack = nlp.variable(f"{rid}_speed_slack", 1, 0.0, np.inf)
        x0, px0 = nlp.parameter(f"{rid}_x0", QUAD_NX)
        target, ptarget = nlp.parameter(f"{rid}_target", 2)
        ground, pground = nlp.parameter(f"{rid}_ground", 1)
        traj = ca.horzcat(x0, xs)
        rows = []
        for q in range(n):
            nxt = quad_step_linear(traj[:, q], us[:, q], self.a_d, self.b_d, self.c_d)
            row = [(traj[j, q + 1] - nxt[j], 0.0, 0.0) for j in range(QUAD_NX)]
            # horizontal speed inside a disc (not a box: no sqrt(2) on the diagonal)
            speed2 = xs[3, q] ** 2 + xs[4, q] ** 2 - slack[q]
            rows.append([*row, (speed2, -np.inf, qc.v_max_mps**2)])
        nlp.constrain_steps(rows)
        z_ref = ground + qc.cruise_altitude_m
        hover = ca.repmat(ca.DM(self.u_hover), 1, n)
        terms = {
            "target": cfg.target_weight
            * (ca.sumsqr(xs[:2, :] - ca.repmat(target, 1, n)) + ca.sumsqr(xs[2, :] - z_ref)),
            "input": cfg.input_weight * ca.sumsqr(us - hover),
        }
        slack_cost = BAND_PENALTY * ca.sum2(slack) + SLACK_QUADRATIC * ca.sumsqr(slack)
        robot = _Robot(rid, "quadrotor", ix, iu, px0, ptarget, pground, islack)
        return robot, traj, terms, slack_cost

    def _build_band(self, nlp: _NLPBuilder, positions: Mapping[str, ca.SX]) -> ca.SX:
        """Biped-pair distance band d_l - eps <= d <= d_u + eps (paper Sec. VI), soft.

        The upper bound is switched per tick through ubg (inf unless the pair carries a
        subject): a solver argument, so switching it rebuilds nothing.
        """
        cfg, penalty = self.cfg, ca.SX(0)
        lower2 = (cfg.d_lower_m - cfg.eps_m) ** 2
        self._band_rows: list[np.ndarray] = []
        self._band_slacks: list[tuple[np.ndarray, np.ndarray]] = []
        for a, b in self.pairs:
            s_lo, i_lo = nlp.variable(f"{a}_{b}_band_lo", 1, 0.0, np.inf)
            s_hi, i_hi = nlp.variable(f"{a}_{b}_band_hi", 1, 0.0, np.inf)
            self._band_slacks.append((i_lo[:, 0], i_hi[:, 0]))
            rows = []
            for q in range(self.horizon):
                d2 = ca.sumsqr(positions[a][:, q + 1] - positions[b][:, q + 1])
                rows.append([(d2 + s_lo[q], lower2, np.inf), (d2 - s_hi[q], -np.inf, np.inf)])
            self._band_rows.append(nlp.constrain_steps(rows))
            penalty += BAND_PENALTY * (ca.sum2(s_lo) + ca.sum2(s_hi))
            penalty += SLACK_QUADRATIC * (ca.sumsqr(s_lo) + ca.sumsqr(s_hi))
        return penalty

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
        x0 = {rid: np.asarray(states[rid], dtype=float).ravel() for rid in self._robots}
        inst = SimpleNamespace(
            x0=x0,
            wins={
                rid: windows.get(rid) or SlopeWindow.flat(np.nan_to_num(x0[rid][:2]), self.cfg)
                for rid in self.biped_ids
            },
            carrying={frozenset(c) for c in carrying_pairs},
            slope_on=self.cfg.slope_cost if slope_cost is None else bool(slope_cost),
        )
        inst.p = self._parameters(inst, targets, quad_ground_m or {})
        inst.ubg = self._ubg.copy()
        upper2 = (self.cfg.d_upper_m + self.cfg.eps_m) ** 2
        for (a, b), rows in zip(self.pairs, self._band_rows, strict=True):
            if frozenset((a, b)) in inst.carrying:
                inst.ubg[rows[:, 1]] = upper2

        if not np.all(np.isfinite(inst.p)):
            return self._fallback(inst, "non-finite input", t0)
        cold = self._warm is None
        w0, lam_x0, lam_g0 = self._initial_guess(inst)
        iters = 0
        # a cold start may take more than max_iter: resume from the iterate (a warm start)
        for _ in range(1 + (COLD_START_RESUMES if cold else 0)):
            try:
                sol = self._solver(
                    x0=w0,
                    p=inst.p,
                    lbx=self._lbw,
                    ubx=self._ubw,
                    lbg=self._lbg,
                    ubg=inst.ubg,
                    lam_x0=lam_x0,
                    lam_g0=lam_g0,
                )
            except RuntimeError as err:  # IPOPT can throw on NaN evaluations
                self._warm = None
                return self._fallback(inst, f"solver error: {err}", t0, iterations=iters)
            iters += int(self._solver.stats().get("iter_count", 0))
            if self._solver.stats().get("return_status") != "Maximum_Iterations_Exceeded":
                break
            w0, lam_x0, lam_g0 = (np.asarray(sol[k]).ravel() for k in ("x", "lam_x", "lam_g"))
        status = str(self._solver.stats().get("return_status", "unknown"))
        w = np.asarray(sol["x"]).ravel()
        g = np.asarray(sol["g"]).ravel()
        violation = max(
            float(np.max(self._lbg - g, initial=0.0)), float(np.max(g - inst.ubg, initial=0.0))
        )
        finite = bool(np.all(np.isfinite(w))) and float(np.max(np.abs(w))) < 1e6
        # even an unconverged iterate is the best start for the next tick (the robots move
        # little in a step), so a hard instance converges over a few ticks
        self._warm = (
            SimpleNamespace(
                w=w, lam_x=np.asarray(sol["lam_x"]).ravel(), lam_g=np.asarray(sol["lam_g"]).ravel()
            )
            if finite
            else None
        )
        # an iterate stopped at max_iter is kept if feasible: IPOPT's iterates are interior
        converged = status in _IPOPT_OK or status == "Maximum_Iterations_Exceeded"
        if not (finite and converged and violation <= FEASIBILITY_TOL):
            return self._fallback(inst, status, t0, iterations=iters)
        self._executing = w
        return self._make_plan(w, inst, status, True, None, iters, t0)

    def reset(self) -> None:
        """Forget the previous solution and plan (next solve is a cold start)."""
        self._warm = self._executing = None

    def _parameters(
        self, inst: SimpleNamespace, targets: Mapping[str, object], ground: Mapping[str, float]
    ) -> np.ndarray:
        p = np.zeros(self.n_p)
        p[self._p_slope_on] = 1.0 if inst.slope_on else 0.0
        for rid, rob in self._robots.items():
            p[rob.p_x0] = inst.x0[rid]
            p[rob.p_target] = np.asarray(targets.get(rid, inst.x0[rid][:2]), dtype=float)
            if rob.kind == "biped":
                p[rob.p_extra] = _window_parameters(inst.wins[rid], self.cfg)
                p[rob.p_bearing] = _bearing(inst.x0[rid][:2], p[rob.p_target])
            else:
                p[rob.p_extra] = ground.get(rid, 0.0)
        return p

    # -- initial values ----------------------------------------------------------------------------
    def _initial_guess(self, inst: SimpleNamespace) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Previous solution shifted one step (primal and duals), else a heuristic rollout."""
        if self._warm is not None:
            prev = self._warm
            return prev.w[self._shift_w], prev.lam_x[self._shift_w], prev.lam_g[self._shift_g]
        w0 = np.zeros(self.n_w)
        for rid, rob in self._robots.items():
            target = inst.p[rob.p_target]
            if rob.kind == "biped":
                xs, us = self._biped_rollout(inst.x0[rid], target)
            else:
                xs, us = self._quad_rollout(inst.x0[rid], target, float(inst.p[rob.p_extra][0]))
            w0[rob.x] = xs[1:]
            w0[rob.u] = us
            if rob.speed_slack is not None:  # slacks that make the guess satisfy the bounds
                speed2 = np.sum(xs[1:, 3:5] ** 2, axis=1)
                w0[rob.speed_slack[:, 0]] = np.maximum(speed2 - self.quad.v_max_mps**2, 0.0)
        lower2 = (self.cfg.d_lower_m - self.cfg.eps_m) ** 2
        for (a, b), (i_lo, i_hi), rows in zip(
            self.pairs, self._band_slacks, self._band_rows, strict=True
        ):
            d2 = np.sum((w0[self._robots[a].x[:, :2]] - w0[self._robots[b].x[:, :2]]) ** 2, axis=1)
            w0[i_lo] = np.maximum(lower2 - d2, 0.0)
            w0[i_hi] = np.maximum(d2 - inst.ubg[rows[:, 1]], 0.0)
        return w0, np.zeros(self.n_w), np.zeros(self.n_g)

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
            xs.append(lip_step(x, us[-1], 0.0, self.biped, self.step_s))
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
            xs.append(quad_step_linear(x, u, self.a_d, self.b_d, self.c_d))
        return np.array(xs), np.array(us)

    # -- fallbacks ---------------------------------------------------------------------------------
    def _fallback(self, inst: SimpleNamespace, status: str, t0: float, iterations: int = 0) -> Plan:
        """The plan being executed, shifted one step, if it still fits the measured states and
        keeps the band and bounds; else a safe stop.

        Either is re-simulated from the measured states through the numpy twins of the NLP's
        dynamics, so the plan returned is always dynamically consistent; it becomes the plan
        being executed, so consecutive failures shift it again.
        """
        prev, self._executing = self._executing, None
        consistent = all(np.all(np.isfinite(x)) for x in inst.x0.values())
        inst.x0 = {rid: np.nan_to_num(x) for rid, x in inst.x0.items()}
        inst.p = np.nan_to_num(inst.p)
        if prev is not None and consistent:
            old = {rid: prev[rob.x] for rid, rob in self._robots.items()}
            if all(
                np.linalg.norm(old[rid][0, :2] - inst.x0[rid][:2]) <= CONSISTENCY_TOL_M
                for rid in self._robots
            ):
                inputs = {
                    rid: np.vstack([prev[rob.u][1:], self._stop_inputs(rid, old[rid][-1])[:1]])
                    for rid, rob in self._robots.items()
                }
                w = self._pack(inst, inputs)
                plan = self._make_plan(w, inst, status, False, "shifted", iterations, t0)
                if plan.feasible:
                    self._executing = w
                    return plan
        inputs = {rid: self._stop_inputs(rid, inst.x0[rid]) for rid in self._robots}
        w = self._pack(inst, inputs)
        self._executing = w
        return self._make_plan(w, inst, status, False, "stop", iterations, t0)

    def _stop_inputs(self, rid: str, x: np.ndarray) -> np.ndarray:
        """Bipeds: one decelerating foot placement, then standing; quadrotors: hover in place."""
        if self._robots[rid].kind == "biped":
            us = np.zeros((self.horizon, BIPED_NU))
            us[0, 0] = lip_stop_foot_m(float(x[3]), self.biped, self.step_s)
            return us
        ground = float(x[2]) - self.quad.cruise_altitude_m  # hold the current altitude
        return self._quad_rollout(x, x[:2], ground)[1]

    def _pack(self, inst: SimpleNamespace, inputs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Decision vector of inputs rolled out from inst.x0 through the numpy model twins."""
        w = np.zeros(self.n_w)
        for rid, us in inputs.items():
            rob, xs = self._robots[rid], [inst.x0[rid]]
            for u in us:
                x = xs[-1]
                if rob.kind == "biped":
                    gx, gy = inst.wins[rid].gradient(x[:2])
                    sag, _ = local_slopes(gx, gy, x[4])
                    xs.append(lip_step(x, u, sag, self.biped, self.step_s))
                else:
                    xs.append(quad_step_linear(x, u, self.a_d, self.b_d, self.c_d))
            w[rob.x] = np.array(xs[1:])
            w[rob.u] = us
        return w

    # -- plan assembly -----------------------------------------------------------------------------
    def _make_plan(
        self,
        w: np.ndarray,
        inst: SimpleNamespace,
        status: str,
        ok: bool,
        fallback: str | None,
        iterations: int,
        t0: float,
    ) -> Plan:
        terms, objective, lateral = (np.asarray(v).ravel() for v in self._terms_fn(w, inst.p))
        costs: dict[str, dict[str, float]] = {rid: {} for rid in self._robots}
        for (rid, name), value in zip(self._term_names, terms, strict=True):
            costs[rid][name] = float(value)
        states = {
            rid: np.vstack([inst.x0[rid][None, :], w[rob.x]]) for rid, rob in self._robots.items()
        }
        inputs = {rid: w[rob.u].copy() for rid, rob in self._robots.items()}
        lat = lateral.reshape(len(self.biped_ids), self.horizon) if self.biped_ids else lateral
        violations, band = self._violations(states, inst.carrying)
        return Plan(
            states=states,
            inputs=inputs,
            costs=costs,
            lateral_slope={rid: lat[i].copy() for i, rid in enumerate(self.biped_ids)},
            status=status,
            ok=ok,
            fallback=fallback,
            feasible=not violations,
            band_violation_m=band,
            iterations=iterations,
            solve_ms=(time.perf_counter() - t0) * 1e3,
            total_cost=float(objective[0]),
            violations=tuple(violations),
        )

    def _violations(
        self, states: Mapping[str, np.ndarray], carrying: set[frozenset[str]]
    ) -> tuple[list[str], float]:
        """Band and state-bound violations of a plan over steps 1..N, checked in numpy."""
        cfg, out, worst = self.cfg, [], 0.0
        for a, b in self.pairs:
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
        for rid in self.biped_ids:
            v = states[rid][1:, 3]
            if np.any(v > self.biped.v_max_mps + VIOLATION_TOL_M) or np.any(
                v < self.biped.v_min_mps - VIOLATION_TOL_M
            ):
                out.append(f"velocity:{rid}")
        for rid in self.quad_ids:
            speed = np.linalg.norm(states[rid][1:, 3:5], axis=1)
            if np.any(speed > self.quad.v_max_mps + VIOLATION_TOL_M):
                out.append(f"speed:{rid}")
        return out, max(worst, 0.0)


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------


def _window_gradient(
    x: ca.SX, y: ca.SX, origin: ca.SX, coef_x: ca.SX, coef_y: ca.SX, half_m: float
) -> tuple[ca.SX, ca.SX]:
    """(gx, gy) of the window polynomial at (x, y), symbolic in position and coefficients."""
    bx, by = _basis(x, y, origin, half_m, coef_x.shape[0] - 1, _CA)
    return ca.mtimes([bx, coef_x, by.T]), ca.mtimes([bx, coef_y, by.T])


def _bearing(xy: np.ndarray, target: np.ndarray, reach_m: float = 0.5) -> np.ndarray:
    """(unit vector from xy to target, squared distance); zeros within `reach_m`."""
    d = np.asarray(target, dtype=float) - np.asarray(xy, dtype=float)
    dist = float(np.hypot(d[0], d[1]))
    return np.array([d[0] / dist, d[1] / dist, dist**2]) if dist > reach_m else np.zeros(3)


def _window_parameters(win: SlopeWindow, cfg: MPCConfig) -> np.ndarray:
    """Parameter slice of one biped's window: origin, then both coefficient grids (row-major)."""
    k = cfg.window_cells
    if win.gx.shape != (k, k) or win.gy.shape != (k, k):
        raise ValueError(f"window grids must be ({k}, {k}), got {win.gx.shape}, {win.gy.shape}")
    if not math.isclose(win.spacing_m, window_spacing_m(cfg), rel_tol=1e-9):
        raise ValueError(f"window spacing {win.spacing_m} != {window_spacing_m(cfg)} m")
    cx, cy = win.coefficients()
    return np.concatenate([np.asarray(win.origin_xy, dtype=float), cx.ravel(), cy.ravel()])


def _hover_lqr_gain(a_d: np.ndarray, b_d: np.ndarray) -> np.ndarray:
    """Discrete LQR gain of the hover linearization: the fallback position hold."""
    q = np.diag([1.0, 1.0, 2.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.01, 0.01])
    r = np.diag([20.0, 20.0, 1.0])
    s = scipy.linalg.solve_discrete_are(a_d, b_d, q, r)
    return np.linalg.solve(r + b_d.T @ s @ b_d, b_d.T @ s @ a_d)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
