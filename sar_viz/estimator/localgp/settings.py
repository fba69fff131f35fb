"""The numerical settings of a local GP: one frozen dataclass, handed to each part that needs it."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LocalGPSettings:
    """Numerical settings of a `LocalGP` (defaults meet the accuracy bounds tested in
    tests/test_localgp.py)."""

    window: int = 20
    """Side of a moving window in lattice steps (21 m for the terrain's l = 1.75 m)."""
    inner_margin: int = 6
    """A cluster of new points (a robot's footprint) is solved in a hot window only if its
    centre lies at least this many lattice steps inside its edges; otherwise a new window is
    centred on it."""
    point_margin: int = 3
    """Every point of a cluster must also lie at least this many steps inside the window (a
    footprint straddling the inner region's edge stays in one window)."""
    max_windows: int = 32
    """Hot windows kept (least recently used dropped): at least one per robot that senses
    (1.3 MB each)."""
    scratch_radius_lengthscales: float = 6.0
    """A variance computed from scratch uses the data within this many lengthscales of the
    query's tile (the exact GP on them), or the window model when there are many."""
    max_latency_updates: int = 1
    """A change enters the model at the latest this many `update` calls after it was made
    (1: in the same call). Larger values batch each region's changes (cheaper per change); the
    model and `data()` then lag the sensed samples by up to that many calls."""
    batch_points: int = 8
    """A region's queued changes are processed as soon as there are this many."""
    bulk_points: int = 300
    """A batch with more points than this (or any batch of more than 20 into an empty model:
    an initial data set) is solved by Gauss-Seidel sweeps over windows tiling it instead of
    hot-window updates."""
    bulk_sweeps: int = 3
    """Gauss-Seidel sweeps over the windows of a bulk batch."""
    max_tracked: int = 6
    """Point sets whose variance and mean are tracked (least recently requested dropped;
    permanent ones are not counted)."""
    refresh_tol: float = 1e-2
    """A hot window is refreshed (one Gauss-Seidel step) before its next update once the weights
    near it changed by more than this (a bound on the change of the mean, target units). A
    window never solved (new, or rebuilt after a removal) is refreshed whatever this is."""
    propagate_tol: float = 1e-2
    """If an update changes the mean by more than this near a window's edge, Gauss-Seidel
    steps are taken on the neighbouring windows (see `WindowSolver.propagate`)."""
    max_propagation: int = 8
    """At most this many such steps per `update` call."""
    idle_updates: int = 10
    """A hot window not used for this many `update` calls is dropped instead of being told
    about observations near it."""
    max_pending: int = 200
    """A hot window that would have more observations of other windows to fold in is dropped
    (rebuilding it is then cheaper)."""
