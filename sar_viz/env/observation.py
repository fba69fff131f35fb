"""What one searching robot observes: its own state, local windows of the estimates, the candidates.

The same function builds the observation inside the PettingZoo environment (`sar_viz.env`) and
inside a search policy plugged into a mission (`ObservationSearch`), so a policy trained on the
environment sees in a mission what it saw in training. It reads only what a search policy may
read (`SearchContext`): the robot's own state and target, the belief and terrain *estimates*
through `BeliefEstimate.ucb` and `TerrainEstimate.slope_magnitude_lookup`, the candidates and
which are retired, the step. Never the ground truth.

The windows sit on a lattice fixed to the map (nodes every half candidate spacing, so every
candidate is a node): a window is the k x k nodes around the node nearest the robot. A fixed
lattice bounds the points ever asked of the belief (the local GP tracks every point it was asked
for, paper-scale maps included: at most (2 nx + 1)(2 ny + 1) nodes), where windows centred on
the robot's exact position would add k^2 new points every step.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sar_viz.config import Scenario
from sar_viz.kinds import profile
from sar_viz.messages import BeliefEstimate, TerrainEstimate
from sar_viz.planner.auction import candidate_grid

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
Observation = dict[str, np.ndarray]
"""One robot's observation: the keys of `OBSERVATION_KEYS`, float32 arrays (the mask int8)."""

DEFAULT_WINDOW_CELLS = 7
MAX_WINDOW_CELLS = 63
SELF_FEATURES = ("x", "y", "cos_heading", "sin_heading", "biped", "quadrotor", "searching",
                 "target_x", "target_y", "step")
"""`obs["self"]`, in order: position and target as fractions of the map's sides, the heading's
cosine and sine, the kind (one-hot), 1 while the robot searches, the step the action is for as a
fraction of `max_steps`."""
WINDOW_CHANNELS = ("belief_mean", "belief_std", "slope", "inside")
"""`obs["window"][c]`, in order: the belief mean (clipped to [0, 1]), the belief std over the
belief prior's std (clipped to [0, 1]), the terrain estimate's slope magnitude |grad mu_e|
(clipped to [0, 1] m/m, i.e. 45 degrees), 1 where the node is inside the map (0 outside: every
channel is 0 there)."""
CANDIDATE_FEATURES = ("dx", "dy", "belief_mean", "belief_std", "in_window")
"""`obs["candidates"][i]`, in order: the candidate's offset from the robot as fractions of the
map's sides, the belief mean and scaled std there (as in the window), 1 if the candidate is a node
of the robot's window."""
OBSERVATION_KEYS = ("self", "window", "candidates", "action_mask")


@dataclass(frozen=True, eq=False)
class ObservationLayout:
    """The shapes and scales of the observation, fixed per scenario."""

    size_m: tuple[float, float]
    candidates: FloatArray
    """(T, 2) the planner's candidates [m] (`auction.candidate_grid`)."""
    window_cells: int
    """k: the window is k x k lattice nodes (odd)."""
    spacing_m: tuple[float, float]
    """Lattice spacing along x and y: half the candidate spacing [m]."""
    belief_std: float
    """The belief prior's std (`[belief] signal_std`): the std channels are divided by it."""
    max_steps: int

    @classmethod
    def for_scenario(cls, scenario: Scenario, window_cells: int = DEFAULT_WINDOW_CELLS,
                     max_steps: int | None = None) -> ObservationLayout:
        """The layout for a scenario; ValueError (one line) for a window size that is not an
        odd integer in [1, MAX_WINDOW_CELLS]."""
        if (isinstance(window_cells, bool) or not isinstance(window_cells, int)
                or not 1 <= window_cells <= MAX_WINDOW_CELLS or window_cells % 2 == 0):
            raise ValueError(f"window_cells: expected an odd integer from 1 to "
                             f"{MAX_WINDOW_CELLS}, got {window_cells!r}")
        sx, sy = (float(v) for v in scenario.map.size_m)
        cand = candidate_grid((sx, sy), scenario.assignment.n_candidates)
        nx, ny = len(np.unique(cand[:, 0])), len(np.unique(cand[:, 1]))
        return cls(size_m=(sx, sy), candidates=cand, window_cells=window_cells,
                   spacing_m=(sx / nx / 2.0, sy / ny / 2.0),
                   belief_std=float(scenario.belief.signal_std),
                   max_steps=scenario.mission.max_steps if max_steps is None else max_steps)

    @property
    def n_candidates(self) -> int:
        return int(self.candidates.shape[0])

    @property
    def last_node(self) -> tuple[int, int]:
        """The lattice's last node index along x and y (node j is at j * spacing)."""
        return (round(self.size_m[0] / self.spacing_m[0]),
                round(self.size_m[1] / self.spacing_m[1]))

    def node_of(self, xy: FloatArray) -> tuple[int, int]:
        """The lattice node nearest a point (clamped to the map)."""
        jx = min(max(round(float(xy[0]) / self.spacing_m[0]), 0), self.last_node[0])
        jy = min(max(round(float(xy[1]) / self.spacing_m[1]), 0), self.last_node[1])
        return jx, jy

    def candidate_nodes(self) -> IntArray:
        """(T, 2) each candidate's lattice node (candidates sit on odd nodes)."""
        nodes: IntArray = np.rint(self.candidates / np.asarray(self.spacing_m)).astype(np.int64)
        return nodes


@dataclass(frozen=True, eq=False)
class RobotFacts:
    """What a robot knows of itself this step."""

    id: str
    kind: str
    state: FloatArray
    searching: bool
    target_m: tuple[float, float]


def observe(layout: ObservationLayout, robots: Sequence[RobotFacts], belief: BeliefEstimate,
            terrain: TerrainEstimate, retired: NDArray[np.bool_], step: int,
            ) -> dict[str, Observation]:
    """Every robot's observation. The belief is asked once for the union of the windows and the
    candidates (mean = ucb at alpha 0, std = ucb at alpha 1 minus the mean)."""
    half = layout.window_cells // 2
    offsets = np.arange(-half, half + 1)
    last = np.asarray(layout.last_node)
    centres = {r.id: layout.node_of(r.state[:2]) for r in robots}
    # the window nodes of every robot, in one sorted set of keys jx * (Jy + 1) + jy
    stride = int(last[1]) + 1
    keys = []
    for jx, jy in centres.values():
        gx, gy = np.meshgrid(jx + offsets, jy + offsets, indexing="xy")  # image (y, x)
        inside = (gx >= 0) & (gx <= last[0]) & (gy >= 0) & (gy <= last[1])
        keys.append((gx * stride + gy)[inside])
    nodes = np.unique(np.concatenate(keys)) if keys else np.zeros(0, dtype=np.int64)
    node_xy = np.column_stack([nodes // stride * layout.spacing_m[0],
                               nodes % stride * layout.spacing_m[1]])
    points = np.concatenate([node_xy, layout.candidates])
    mean = belief.ucb(points, 0.0)
    std = belief.ucb(points, 1.0) - mean
    mean = np.clip(mean, 0.0, 1.0)
    std = np.clip(std / layout.belief_std, 0.0, 1.0)
    slope = np.clip(terrain.slope_magnitude_lookup(node_xy), 0.0, 1.0)
    n_nodes = len(nodes)
    cand_mean, cand_std = mean[n_nodes:], std[n_nodes:]
    cand_nodes = layout.candidate_nodes()
    mask = (~np.asarray(retired, dtype=bool)).astype(np.int8)
    sx, sy = layout.size_m
    out: dict[str, Observation] = {}
    for r in robots:
        jx, jy = centres[r.id]
        gx, gy = np.meshgrid(jx + offsets, jy + offsets, indexing="xy")
        inside = (gx >= 0) & (gx <= last[0]) & (gy >= 0) & (gy <= last[1])
        window = np.zeros((len(WINDOW_CHANNELS), layout.window_cells, layout.window_cells),
                          dtype=np.float32)
        at = np.searchsorted(nodes, (gx * stride + gy)[inside])
        window[0][inside] = mean[at]
        window[1][inside] = std[at]
        window[2][inside] = slope[at]
        window[3][inside] = 1.0
        xy = r.state[:2]
        heading = profile(r.kind).heading_rad(r.state)
        own = np.array([xy[0] / sx, xy[1] / sy, math.cos(heading), math.sin(heading),
                        r.kind == "biped", r.kind == "quadrotor", r.searching,
                        r.target_m[0] / sx, r.target_m[1] / sy,
                        min(step / layout.max_steps, 1.0)], dtype=np.float64)
        in_window = np.all(np.abs(cand_nodes - np.array([jx, jy])) <= half, axis=1)
        candidates = np.column_stack([
            (layout.candidates[:, 0] - xy[0]) / sx, (layout.candidates[:, 1] - xy[1]) / sy,
            cand_mean, cand_std, in_window])
        out[r.id] = {
            "self": np.clip(own, -1.0, 1.0).astype(np.float32),
            "window": window,
            "candidates": np.clip(candidates, -1.0, 1.0).astype(np.float32),
            "action_mask": mask.copy(),
        }
    return out


def observation_bounds(layout: ObservationLayout) -> Mapping[str, tuple[float, float,
                                                                       tuple[int, ...], type]]:
    """Per key: (low, high, shape, dtype) of the observation (the spaces are built from it)."""
    k, t = layout.window_cells, layout.n_candidates
    return {
        "self": (-1.0, 1.0, (len(SELF_FEATURES),), np.float32),
        "window": (0.0, 1.0, (len(WINDOW_CHANNELS), k, k), np.float32),
        "candidates": (-1.0, 1.0, (t, len(CANDIDATE_FEATURES)), np.float32),
        "action_mask": (0, 1, (t,), np.int8),
    }
