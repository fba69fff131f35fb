"""The estimator role: what the team believes about the terrain and the subjects' whereabouts.

`estimator` is the role, `maps` the terrain and belief maps it keeps, `gp` the exact Gaussian
process (the reference) and `localgp` the local GP that bounds a large map's cost.
"""

from sar_viz.estimator.estimator import METRICS_GRID, Estimator

__all__ = ["METRICS_GRID", "Estimator"]
