"""Models against independent references: scipy's ODE solver and the CasADi/numpy twins."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sar_viz.config import BipedConfig, QuadrotorConfig
from sar_viz.kinds.dynamics import (
    lip_step,
    lip_stop_foot_m,
    local_slopes,
    quad_discretize,
    quad_dynamics,
    quad_hover_input,
    quad_linearization,
    quad_step_linear,
    quad_step_plant,
)

BIPED = BipedConfig()
QUAD = QuadrotorConfig()
STEP_S = 0.4
ODE_TOL = dict(rtol=1e-11, atol=1e-12)


def _lip_ode_world(state: np.ndarray, u: np.ndarray, slope_sag: float) -> np.ndarray:
    """Integrate x'' = beta^2 (x - foot) in the plane with the foot fixed for the whole step."""
    x, y, z, v, theta = state
    heading = np.array([np.cos(theta), np.sin(theta)])
    foot = np.array([x, y]) + u[0] * heading
    beta2 = BIPED.beta**2

    def rhs(_t: float, s: np.ndarray) -> np.ndarray:
        p, vel = s[:2], s[2:4]
        # dz/dt follows the ground along the direction of travel
        return np.concatenate([vel, beta2 * (p - foot), [slope_sag * vel @ heading]])

    s0 = np.concatenate([[x, y], v * heading, [z]])
    sol = solve_ivp(rhs, (0.0, STEP_S), s0, method="DOP853", **ODE_TOL)
    end = sol.y[:, -1]
    return np.array([end[0], end[1], end[4], end[2:4] @ heading, theta + u[1]])


@pytest.mark.parametrize(
    "state, u, slope",
    [
        ((0.0, 0.0, 0.0, 0.3, 0.0), (0.05, 0.0), 0.0),
        ((1.0, -2.0, 0.5, 0.4, 0.7), (0.1, 0.2), 0.15),
        ((3.0, 4.0, -1.0, -0.1, -2.5), (-0.1, -0.26), -0.3),
        ((0.0, 0.0, 0.0, 0.0, 1.2), (0.4, 0.0), 0.05),
    ],
)
def test_lip_step_matches_pendulum_ode(state, u, slope) -> None:
    state, u = np.array(state), np.array(u)
    expected = _lip_ode_world(state, u, slope)
    np.testing.assert_allclose(lip_step(state, u, slope, BIPED, STEP_S), expected, atol=1e-6)


def test_lip_step_batched_numpy_matches_single() -> None:
    rng = np.random.default_rng(0)
    states = rng.normal(size=(6, 5))
    inputs = rng.normal(scale=0.1, size=(6, 2))
    slopes = rng.normal(scale=0.2, size=6)
    batched = lip_step(states, inputs, slopes, BIPED, STEP_S)
    single = [
        lip_step(s, u, g, BIPED, STEP_S) for s, u, g in zip(states, inputs, slopes, strict=True)
    ]
    np.testing.assert_allclose(batched, np.array(single), atol=1e-14)


def test_lip_step_casadi_equals_numpy() -> None:
    x, u, g = ca.SX.sym("x", 5), ca.SX.sym("u", 2), ca.SX.sym("g")
    f = ca.Function("lip", [x, u, g], [lip_step(x, u, g, BIPED, STEP_S)])
    state, inp = np.array([1.0, 2.0, 0.3, 0.25, 0.4]), np.array([0.08, -0.1])
    np.testing.assert_allclose(
        np.asarray(f(state, inp, 0.2)).ravel(), lip_step(state, inp, 0.2, BIPED, STEP_S), atol=1e-14
    )


def test_lip_stop_foot_zeroes_velocity() -> None:
    for v in (0.0, 0.2, 0.4):
        u_f = lip_stop_foot_m(v, BIPED, STEP_S)
        nxt = lip_step(np.array([0, 0, 0, v, 0.0]), np.array([u_f, 0.0]), 0.0, BIPED, STEP_S)
        assert abs(nxt[3]) < 1e-12


def test_local_slopes_rotate_gradient() -> None:
    # a plane rising along +y, walked with heading +y: all sagittal; heading +x: all lateral
    sag, lat = local_slopes(0.0, 0.3, np.pi / 2)
    assert sag == pytest.approx(0.3) and lat == pytest.approx(0.0, abs=1e-15)
    sag, lat = local_slopes(0.0, 0.3, 0.0)
    assert sag == pytest.approx(0.0) and lat == pytest.approx(0.3)


def _linear_ode_zoh(state: np.ndarray, u: np.ndarray) -> np.ndarray:
    a, b, c = quad_linearization(QUAD)
    sol = solve_ivp(
        lambda _t, s: a @ s + b @ u + c, (0.0, STEP_S), state, method="DOP853", **ODE_TOL
    )
    return sol.y[:, -1]


def test_quad_discrete_model_matches_linear_ode_under_zoh() -> None:
    a_d, b_d, c_d = quad_discretize(QUAD, STEP_S)
    rng = np.random.default_rng(1)
    for _ in range(4):
        state = rng.normal(size=10) * np.array([5, 5, 3, 1, 1, 0.5, 0.2, 0.2, 1, 1])
        u = quad_hover_input(QUAD) + rng.uniform(-0.35, 0.35, size=3)
        np.testing.assert_allclose(
            quad_step_linear(state, u, a_d, b_d, c_d), _linear_ode_zoh(state, u), atol=1e-6
        )


def test_quad_hover_is_equilibrium() -> None:
    hover = np.array([1.0, 2.0, 3.0] + [0.0] * 7)
    np.testing.assert_allclose(quad_dynamics(hover, quad_hover_input(QUAD), QUAD), 0.0, atol=1e-12)
    a_d, b_d, c_d = quad_discretize(QUAD, STEP_S)
    np.testing.assert_allclose(
        quad_step_linear(hover, quad_hover_input(QUAD), a_d, b_d, c_d), hover, atol=1e-12
    )


def test_quad_plant_matches_nonlinear_ode() -> None:
    state = np.array([0.0, 1.0, 3.0, 1.0, -0.5, 0.2, 0.3, -0.25, 0.5, -1.0])
    u = np.array([0.3, -0.35, 11.5])
    sol = solve_ivp(
        lambda _t, s: quad_dynamics(s, u, QUAD), (0.0, STEP_S), state, method="DOP853", **ODE_TOL
    )
    np.testing.assert_allclose(quad_step_plant(state, u, QUAD, STEP_S), sol.y[:, -1], atol=1e-8)


def test_quad_plant_stays_near_linear_prediction_close_to_hover() -> None:
    a_d, b_d, c_d = quad_discretize(QUAD, STEP_S)
    x_lin = x_nl = np.array([0.0, 0.0, 3.0] + [0.0] * 7)
    rng = np.random.default_rng(2)
    for _ in range(10):  # 4 s of small random commands
        u = quad_hover_input(QUAD) + rng.uniform(-0.05, 0.05, size=3)
        x_lin = quad_step_linear(x_lin, u, a_d, b_d, c_d)
        x_nl = quad_step_plant(x_nl, u, QUAD, STEP_S)
    assert np.max(np.abs(x_lin - x_nl)) < 2e-3  # tan(theta) - theta ~ theta^3 / 3
    assert np.max(np.abs(x_lin[:3])) > 0.05  # ... and the commands did move it


def test_quad_casadi_equals_numpy() -> None:
    x, u = ca.SX.sym("x", 10), ca.SX.sym("u", 3)
    a_d, b_d, c_d = quad_discretize(QUAD, STEP_S)
    f = ca.Function("f", [x, u], [quad_dynamics(x, u, QUAD), quad_step_linear(x, u, a_d, b_d, c_d)])
    state = np.array([0.0, 1.0, 3.0, 1.0, -0.5, 0.2, 0.3, -0.25, 0.5, -1.0])
    inp = np.array([0.1, -0.2, 11.0])
    dyn, lin = f(state, inp)
    np.testing.assert_allclose(np.asarray(dyn).ravel(), quad_dynamics(state, inp, QUAD), atol=1e-12)
    np.testing.assert_allclose(
        np.asarray(lin).ravel(), quad_step_linear(state, inp, a_d, b_d, c_d), atol=1e-12
    )
    plant = ca.Function("p", [x, u], [quad_step_plant(x, u, QUAD, STEP_S)])
    np.testing.assert_allclose(
        np.asarray(plant(state, inp)).ravel(), quad_step_plant(state, inp, QUAD, STEP_S), atol=1e-12
    )
