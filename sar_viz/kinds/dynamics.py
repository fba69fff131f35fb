"""Robot dynamics: the LIP step-to-step map of a biped and the 10-D near-hover quadrotor.

Every function that is plain arithmetic is written once and works on numpy arrays and on CasADi
symbols alike: the array namespace is picked from the arguments (`_ops`), so the MPC constrains
exactly the map the mission simulates. Only the matrix exponential (`quad_discretize`) and the
fine-step plant are numpy-only by nature.

Conventions: biped state (x, y, z, v, theta), input (u_f, u_dtheta) (paper Eq. 1, SPEC section 3);
quadrotor state (x, y, z, vx, vy, vz, theta_x, theta_y, omega_x, omega_y), input (a_x, a_y, a_z)
(FaSTrack 10-D model, SPEC section 2). A numpy state may carry leading batch axes: the last axis
is the state's.
"""

from __future__ import annotations

import functools
import math
from types import SimpleNamespace
from typing import Any

import casadi as ca
import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from sar_viz.config import BipedConfig, QuadrotorConfig

BIPED_NX = 5
BIPED_NU = 2
QUAD_NX = 10
QUAD_NU = 3

_CASADI_TYPES = (ca.SX, ca.MX, ca.DM)

TwinIn = ArrayLike | ca.SX | ca.MX | ca.DM
"""What a twin function takes: numpy array-likes (floats, sequences, arrays, with leading batch
axes) or CasADi expressions; any mix of the two."""
Twin = Any
"""What a twin function returns: a float array for numpy arguments, a CasADi expression if any
argument is one (`_ops`). `Any`, not a union, because the kind follows every argument together
(a float slope with an SX state gives SX), which an annotation cannot say short of an overload
per mix, and a union would make each caller narrow what it already knows; the callers fix the
kind they passed (`np.asarray(...)`, `cast(ca.SX, ...)`)."""

_NUMPY_OPS = SimpleNamespace(
    sin=np.sin,
    cos=np.cos,
    tan=np.tan,
    get=lambda a, i: a[..., i],
    stack=lambda parts: np.stack(np.broadcast_arrays(*parts), axis=-1),
)
_CASADI_OPS = SimpleNamespace(
    sin=ca.sin,
    cos=ca.cos,
    tan=ca.tan,
    get=lambda a, i: a[i],
    stack=lambda parts: ca.vertcat(*parts),
)


def _ops(*args: object) -> SimpleNamespace:
    """The namespace that fits the arguments: CasADi if any of them is symbolic (or a DM)."""
    if any(isinstance(a, _CASADI_TYPES) for a in args):
        return _CASADI_OPS
    return _NUMPY_OPS


def _as_input(a: TwinIn) -> Twin:
    return a if isinstance(a, _CASADI_TYPES) else np.asarray(a, dtype=float)


# ---------------------------------------------------------------------------------------------
# Biped: LIP step-to-step map (paper Eq. 1)
# ---------------------------------------------------------------------------------------------


def lip_coefficients(biped: BipedConfig, step_s: float) -> tuple[float, float, float]:
    """(sinh(bD) / b, cosh(bD), b sinh(bD)) of the exact LIP step map over one step D."""
    b = biped.beta
    return math.sinh(b * step_s) / b, math.cosh(b * step_s), b * math.sinh(b * step_s)


def local_slopes(grad_x: TwinIn, grad_y: TwinIn, theta: TwinIn) -> tuple[Twin, Twin]:
    """Rotate the terrain gradient into the robot frame (paper Eq. 11): (sagittal, lateral)."""
    ops = _ops(grad_x, grad_y, theta)
    c, s = ops.cos(theta), ops.sin(theta)
    return c * grad_x + s * grad_y, -s * grad_x + c * grad_y


def lip_step(
    state: TwinIn, u: TwinIn, slope_sag: TwinIn, biped: BipedConfig, step_s: float
) -> Twin:
    """One walking step of the 3-D LIP (paper Eq. 1).

    `u = (u_f, u_dtheta)`: sagittal foot position relative to the CoM [m] and heading change
    [rad]. `slope_sag` is the terrain's sagittal slope at the current step (the caller evaluates
    it from its terrain estimate); it only moves the CoM height, z tracking the ground.
    """
    state, u, slope_sag = _as_input(state), _as_input(u), _as_input(slope_sag)
    ops = _ops(state, u, slope_sag)
    sh_b, ch, b_sh = lip_coefficients(biped, step_s)
    x, y, z, v, theta = (ops.get(state, i) for i in range(BIPED_NX))
    u_f, u_dtheta = ops.get(u, 0), ops.get(u, 1)
    # Exact solution of x'' = beta^2 (x - foot) over D with the foot at x_q + u_f.
    dx = sh_b * v + (1.0 - ch) * u_f
    return ops.stack(
        [
            x + dx * ops.cos(theta),
            y + dx * ops.sin(theta),
            z + slope_sag * dx,
            ch * v - b_sh * u_f,
            theta + u_dtheta,
        ]
    )


def lip_stop_foot_m(v_mps: float, biped: BipedConfig, step_s: float) -> float:
    """Foot placement that brings the sagittal velocity to zero in one step, within bounds."""
    _, ch, b_sh = lip_coefficients(biped, step_s)
    return float(np.clip(ch * v_mps / b_sh, biped.foot_min_m, biped.foot_max_m))


# ---------------------------------------------------------------------------------------------
# Quadrotor: 10-D near-hover model (FaSTrack Eq. 19, SPEC section 2)
# ---------------------------------------------------------------------------------------------


def quad_hover_input(quad: QuadrotorConfig) -> np.ndarray:
    """Input that holds a hover: level attitude commands and thrust a_z = g / kT."""
    return np.array([0.0, 0.0, quad.gravity_mps2 / quad.k_thrust])


def quad_dynamics(state: TwinIn, u: TwinIn, quad: QuadrotorConfig) -> Twin:
    """Continuous nonlinear dynamics dx/dt = f(x, u) of the near-hover quadrotor."""
    state, u = _as_input(state), _as_input(u)
    ops = _ops(state, u)
    _, _, _, vx, vy, vz, th_x, th_y, om_x, om_y = (ops.get(state, i) for i in range(QUAD_NX))
    a_x, a_y, a_z = (ops.get(u, i) for i in range(QUAD_NU))
    g = quad.gravity_mps2
    return ops.stack(
        [
            vx,
            vy,
            vz,
            g * ops.tan(th_x),
            g * ops.tan(th_y),
            quad.k_thrust * a_z - g,
            -quad.d1 * th_x + om_x,
            -quad.d1 * th_y + om_y,
            -quad.d0 * th_x + quad.n0 * a_x,
            -quad.d0 * th_y + quad.n0 * a_y,
        ]
    )


def quad_linearization(quad: QuadrotorConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, c) with f(x, u) ~ A x + B u + c at hover (tan(theta) ~ theta; c holds gravity).

    The model is affine except for tan, so the linearization is the same at every hover point.
    """
    a = np.zeros((QUAD_NX, QUAD_NX))
    b = np.zeros((QUAD_NX, QUAD_NU))
    c = np.zeros(QUAD_NX)
    g = quad.gravity_mps2
    for k in range(3):  # position' = velocity
        a[k, 3 + k] = 1.0
    a[3, 6] = g  # vx' = g theta_x
    a[4, 7] = g  # vy' = g theta_y
    b[5, 2] = quad.k_thrust  # vz' = kT a_z - g
    c[5] = -g
    for k in range(2):  # attitude loops
        a[6 + k, 6 + k] = -quad.d1
        a[6 + k, 8 + k] = 1.0
        a[8 + k, 6 + k] = -quad.d0
        b[8 + k, k] = quad.n0
    return a, b, c


def quad_discretize(
    quad: QuadrotorConfig, step_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization (A_d, B_d, c_d) of the hover linearization.

    x+ = A_d x + B_d u + c_d. The exponential of the augmented matrix [[A, B, c], [0, 0, 0]]
    integrates the affine ODE exactly over D; explicit Euler at D = 0.4 s would diverge next to
    the attitude time constants (SPEC section 2).
    """
    a, b, c = quad_linearization(quad)
    n, m = b.shape
    aug = np.zeros((n + m + 1, n + m + 1))
    aug[:n, :n] = a
    aug[:n, n : n + m] = b
    aug[:n, n + m] = c
    phi = scipy.linalg.expm(aug * step_s)
    return phi[:n, :n], phi[:n, n : n + m], phi[:n, n + m]


def quad_step_linear(
    state: TwinIn, u: TwinIn, a_d: np.ndarray, b_d: np.ndarray, c_d: np.ndarray
) -> Twin:
    """One step of the discrete linear model (numpy, batched on leading axes, or CasADi)."""
    x, w = _as_input(state), _as_input(u)
    if _ops(x, w) is _CASADI_OPS:
        return ca.mtimes(ca.DM(a_d), x) + ca.mtimes(ca.DM(b_d), w) + ca.DM(c_d)
    return x @ a_d.T + w @ b_d.T + c_d


def quad_step_plant(state: TwinIn, u: TwinIn, quad: QuadrotorConfig, step_s: float) -> Twin:
    """The simulated plant: the nonlinear model over one step D under a zero-order-held input,
    integrated with `quad.plant_substeps` classical RK4 sub-steps.

    A single numpy state goes through the same integrator traced once into a CasADi function
    (160 model evaluations in numpy scalars cost ~4 ms a quadrotor a tick; the function ~20 us).
    """
    x, w = _as_input(state), _as_input(u)
    if isinstance(x, np.ndarray) and x.shape == (QUAD_NX,) and np.shape(w) == (QUAD_NU,):
        return np.asarray(_plant_function(quad, step_s)(x, w)).reshape(QUAD_NX)
    return _rk4_plant(x, w, quad, step_s)


def prepare_quad_plant(quad: QuadrotorConfig, step_s: float) -> None:
    """Trace the plant's CasADi function now (~85 ms, once per process and configuration)
    instead of in the first `quad_step_plant` call, which is in the mission's first tick."""
    _plant_function(quad, step_s)


@functools.lru_cache(maxsize=16)
def _plant_function(quad: QuadrotorConfig, step_s: float) -> ca.Function:
    x, u = ca.SX.sym("x", QUAD_NX), ca.SX.sym("u", QUAD_NU)
    return ca.Function("quad_plant", [x, u], [_rk4_plant(x, u, quad, step_s)])


def _rk4_plant(state: Twin, u: Twin, quad: QuadrotorConfig, step_s: float) -> Twin:
    h = step_s / quad.plant_substeps
    x = state
    for _ in range(quad.plant_substeps):
        k1 = quad_dynamics(x, u, quad)
        k2 = quad_dynamics(x + 0.5 * h * k1, u, quad)
        k3 = quad_dynamics(x + 0.5 * h * k2, u, quad)
        k4 = quad_dynamics(x + h * k3, u, quad)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x
