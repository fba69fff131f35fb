"""Local GP maps: bounded cost per update and query, matching the exact GP (SPEC section 4).

Method (after Viset et al. 2022, *local basis functions*, and Vasudevan et al. 2009, *moving
windows*). The RBF kernel is written as a sum of Gaussian bumps on a global lattice,

    k(a, b) = sigma_f^2 exp(-|a - b|^2 / 2 l^2) ~ sum_u phi_u(a) phi_u(b),
    phi_u(x) = c exp(-|x - u|^2 / l^2),  c^2 = 2 sigma_f^2 h^2 / (pi l^2),

with lattice spacing h = 0.6 l (quadrature error ~1e-4 relative) and each bump cut at 5.5 h
(3.3 l) per axis, so a point touches an 11 x 11 patch of weights. The GP is then Bayesian linear
regression on the weights w ~ N(0, I): precision P = I + Phi^T Phi / sigma_n^2 (banded: weights
more than 10 steps apart share no data), posterior mean weights mu = P^-1 Phi^T y / sigma_n^2,
and at any point mean = m + phi(x)^T mu, var = phi(x)^T P^-1 phi(x). The lattice model alone
differs from the exact GP by < 2e-3 m in the mean. What makes it local is how mu and the
variances are kept up to date:

- mu is solved by block Gauss-Seidel with large blocks ("windows" of 20 x 20 weights, 21 m for
  the terrain's l = 1.75 m): a window's weights are solved exactly with the weights around it
  held fixed (P_WW mu_W = eta_W - P_WO mu_O). The window around new data is kept "hot": its
  covariance Sigma_W = P_WW^-1 is stored, and new observations update mu_W and Sigma_W by the
  Kalman / Woodbury rank-k formulas, which keep mu_W the exact window solution; a target change
  (the belief's newest value in a cell) is a right-hand-side change, mu_W += Sigma_W Phi^T dy/s.
  A hot window whose surroundings changed by more than `refresh_tol` is first refreshed by one
  Gauss-Seidel step (exact residual from the data near it). Removing points rebuilds the windows
  they touch (a covariance downdate is numerically unstable). The RBF kernel with little noise
  screens poorly (a datum's influence decays like exp(-r / 2.6 m) for the terrain GP), hence
  windows ~20 m wide with new data at least 6 steps inside; initial data sets are solved by
  Gauss-Seidel sweeps over windows tiling them. An update that still moves the mean by more
  than `propagate_tol` near a window's edge (a datum far from what the map predicted) is carried
  on by Gauss-Seidel steps on the neighbouring windows; otherwise weights farther than a window
  from new data are not updated. Tests bound the resulting difference to the exact GP over the
  whole map.
- Variances are needed on fixed point sets (display grids, metrics grids, candidate targets):
  each is tracked (`track_grid`, `track_points`) and updated with the same rank-k formula,
  var -= diag(Phi_g Z C^-1 Z^T Phi_g^T), Z = Sigma_W Phi_new^T, and recomputed from the window
  model within 1.5 l of new data (where the decrement would carry the window model's error of
  the state before the update). The mean and gradient of a tracked set are updated with every
  change of mu. A variance at an arbitrary point (`predict`) is computed from scratch from the
  data near it (the exact GP on the data within 6 l of its 2 l tile, or the window model
  centred on the tile when those data are more than a window has weights).
- The prior mean: a float, or "data" (the mean of the targets, SPEC section 2). For "data" two
  right-hand sides are solved (targets y and 1), mean = m + phi^T (mu_y - m mu_1), so the
  changing data mean never invalidates anything.
- Changes may be queued and applied per region (`LocalGPSettings.max_latency_updates`,
  queue.py); the model, `data()` and all predictions always describe the same, processed, data.

Costs, with W = 400 weights per window, g the points of the tracked sets within a window's
reach and m the data near a window (bounded by its cells), none of which grows with the number
of data n or the map's size: adding k points to a hot window O(k W^2 + k 11^4 + g W) (a new
window costs O(W^3 + W^2), ~10 ms on the 2-core machine, every few metres a robot moves); mean /
gradient at a point O(11^2); tracked variance, mean and gradient O(1) per point to read; a
refresh O(m 30^2 + W^2); variance at an untracked point O(n_t^3) with n_t <= W the data near its
tile, else O(W^3). Memory: the precision band (half of a 21 x 21 stencil, 1.8 KB per lattice
node over the map plus a window-wide margin, i.e. ~1.7 KB per m^2 for l = 1.75 m: 45 MB for
the 100 x 100 m terrain map), 1.3 MB per hot window (at most `max_windows`), ~160 bytes per
data point, and 8 bytes per field per tracked point (4-7 fields).

The package: `LocalGP` (facade.py) is a thin facade over its parts, each with one job and the
settings and collaborators it needs handed down to it (calls go facade -> parts -> basis, never
back up): the data store (store.py), the lattice of weights and the precision band (lattice.py,
on the kernel factorization of basis.py), the prior mean's right-hand sides (prior.py),
variances from scratch (scratch.py), the tracked sets (tracked.py), the hot windows
(windows.py), the window solver that applies a batch of changes (solver.py) and the update
queue that batches them per region (queue.py). Display tiles (tiles.py) read any GP through
`GridSource`.
"""

from sar_viz.estimator.localgp.basis import LATTICE_PER_LENGTHSCALE, LatticeBasis
from sar_viz.estimator.localgp.facade import LocalGP
from sar_viz.estimator.localgp.settings import LocalGPSettings
from sar_viz.estimator.localgp.tiles import GridSource, TileGrid, TileId, TileLayer
from sar_viz.estimator.localgp.tracked import TrackedSet

__all__ = [
    "LATTICE_PER_LENGTHSCALE",
    "GridSource",
    "LatticeBasis",
    "LocalGP",
    "LocalGPSettings",
    "TileGrid",
    "TileId",
    "TileLayer",
    "TrackedSet",
]
