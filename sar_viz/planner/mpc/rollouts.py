"""Plans without a solver, from the numpy twins of the NLP's dynamics: the cold-start guesses
of robots with no previous iterate, and the safe stop a failed block falls back to."""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from sar_viz.kinds.dynamics import (
    BIPED_NU,
    QUAD_NX,
    lip_coefficients,
    lip_step,
    lip_stop_foot_m,
    quad_step_linear,
)
from sar_viz.planner.mpc.block import BlockModels


class Rollouts:
    """Heuristic rollouts over the horizon for one team's models."""

    def __init__(self, models: BlockModels):
        self.models = models
        self.hold_gain = hover_lqr_gain(models.a_d, models.b_d)
        """Discrete LQR gain of the quadrotor's hover linearization: the position hold."""

    def biped(self, x0: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Turn toward the target and walk at 3/4 of v_max (level ground): a cold-start guess."""
        biped, step_s, horizon = self.models.biped, self.models.cfg.step_s, self.models.cfg.horizon
        _, ch, b_sh = lip_coefficients(biped, step_s)
        dth = math.radians(biped.dtheta_max_deg)
        v_ref = 0.75 * biped.v_max_mps
        xs, us = [x0], []
        for _ in range(horizon):
            x = xs[-1]
            bearing = math.atan2(target[1] - x[1], target[0] - x[0])
            turn = float(np.clip(_wrap(bearing - x[4]), -dth, dth))
            u_f = float(
                np.clip((ch * x[3] - v_ref) / b_sh, biped.foot_min_m, biped.foot_max_m)
            )
            us.append(np.array([u_f, turn]))
            xs.append(np.asarray(lip_step(x, us[-1], 0.0, biped, step_s)))
        return np.array(xs), np.array(us)

    def quad(
        self, x0: np.ndarray, goal_xy: np.ndarray, ground_m: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """LQR toward a hover at goal_xy (error clipped so speeds stay near v_max)."""
        m = self.models
        goal = np.zeros(QUAD_NX)
        goal[:2] = goal_xy
        goal[2] = ground_m + m.quad.cruise_altitude_m
        tilt = m.quad.tilt_max_rad
        xs, us = [x0], []
        for _ in range(m.cfg.horizon):
            x = xs[-1]
            err = x - goal
            err[:3] = np.clip(err[:3], -1.0, 1.0)
            u = m.u_hover - self.hold_gain @ err
            u = np.clip(u, [-tilt, -tilt, 0.0], [tilt, tilt, 2.0 * m.u_hover[2]])
            us.append(u)
            xs.append(np.asarray(quad_step_linear(x, u, m.a_d, m.b_d, m.c_d)))
        return np.array(xs), np.array(us)

    def stop_inputs(self, kind: str, x: np.ndarray) -> np.ndarray:
        """Bipeds: one decelerating foot placement, then standing; quadrotors: hover in place."""
        m = self.models
        if kind == "biped":
            us = np.zeros((m.cfg.horizon, BIPED_NU))
            us[0, 0] = lip_stop_foot_m(float(x[3]), m.biped, m.cfg.step_s)
            return us
        ground = float(x[2]) - m.quad.cruise_altitude_m  # hold the current altitude
        return self.quad(x, x[:2], ground)[1]


def hover_lqr_gain(a_d: np.ndarray, b_d: np.ndarray) -> np.ndarray:
    """Discrete LQR gain of the hover linearization: the fallback position hold."""
    q = np.diag([1.0, 1.0, 2.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.01, 0.01])
    r = np.diag([20.0, 20.0, 1.0])
    s = scipy.linalg.solve_discrete_are(a_d, b_d, q, r)
    return np.linalg.solve(r + b_d.T @ s @ b_d, b_d.T @ s @ a_d)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
