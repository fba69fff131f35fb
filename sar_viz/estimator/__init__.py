"""The estimator role: what the team believes about the terrain and the subjects' whereabouts.

`estimator` is the role, `maps` the terrain and belief maps it keeps, `gp` the exact Gaussian
process (the reference; `gp_grid_variance` keeps its tracked grids' variance) and `localgp` the
local GP that bounds a large map's cost (a package: `LocalGP` is a facade over its parts).
Calls go one way: estimator -> maps -> GP (facade -> parts -> kernel basis); each is handed
its own configuration section and the collaborators it needs.
"""

from sar_viz.estimator.estimator import METRICS_GRID, Estimator

__all__ = ["METRICS_GRID", "Estimator"]
