"""Hot windows: the windows whose covariance Sigma_W = P_WW^-1 is kept, least recently used first.

A window is built from the precision band (one Cholesky factorization and inverse), takes the
clusters of new points whose centre lies well inside it (`owner`), and is told about the
observations other windows took near it (`defer`, folded into Sigma_W by a rank-k update when
it is next used). Windows left behind, or with too much to fold in, are dropped: rebuilding one
if it is ever needed is cheaper. A new window is planned when a batch's points are grouped and
built when its group is applied (`owner`, `materialize`), so one that is dropped before its
group comes is never built.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import get_lapack_funcs
from scipy.linalg.blas import dgemm

from sar_viz.estimator.localgp.basis import HALF, LatticeBasis
from sar_viz.estimator.localgp.lattice import Lattice
from sar_viz.estimator.localgp.settings import LocalGPSettings

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

WindowKey = tuple[int, int]
"""A window's first node (a0, b0)."""


@dataclass
class HotWindow:
    """A hot window: nodes [a0, a0 + n) x [b0, b0 + n) and their covariance Sigma_W = P_WW^-1."""

    a0: int
    b0: int
    n: int
    sigma: FloatArray
    """(n^2, n^2), full symmetric; node (a0 + i, b0 + j) is row i * n + j."""
    dirt_m: float = math.inf
    """Bound on how far mu_W may be from the exact window solution, as a mean change [target
    units]: weights near the window changed since its last refresh (inf: never solved)."""
    last_used: int = 0
    """`update` call in which the window last took points."""
    pending_X: list[FloatArray] = field(default_factory=list)
    """Observations owned by other windows not yet folded into sigma (folded when used)."""
    pending_s: list[FloatArray] = field(default_factory=list)
    """Their signs (+1 added, -1 removed)."""

    @property
    def built(self) -> bool:
        """Sigma_W has been computed (False: a window planned by `HotWindows.owner`, built
        when its group of points is applied: `HotWindows.materialize`)."""
        return self.sigma.size > 0

    @property
    def n_pending(self) -> int:
        return sum(x.shape[0] for x in self.pending_X)

    def holds(self, a_min: int, a_max: int, b_min: int, b_max: int, margin: int) -> bool:
        """The nodes [a_min, a_max] x [b_min, b_max] lie at least `margin` nodes inside."""
        return (self.a0 + margin <= a_min and a_max < self.a0 + self.n - margin
                and self.b0 + margin <= b_min and b_max < self.b0 + self.n - margin)

    def touches(self, a_lo: int, a_hi: int, b_lo: int, b_hi: int) -> bool:
        """The node box [a_lo, a_hi) x [b_lo, b_hi) overlaps the window."""
        return (a_lo < self.a0 + self.n and a_hi > self.a0
                and b_lo < self.b0 + self.n and b_hi > self.b0)

    def phi(self, basis: LatticeBasis, X: FloatArray) -> FloatArray:
        """Phi of the points X restricted to the window's nodes, (k, n^2)."""
        return basis.window_phi(self.a0, self.b0, self.n, X)


class HotWindows:
    """The hot windows, least recently used first (at most `settings.max_windows`)."""

    def __init__(self, basis: LatticeBasis, noise_var: float, settings: LocalGPSettings,
                 lattice: Lattice, stats: dict[str, int]) -> None:
        """`lattice` gives a new window's precision; `stats` counts builds and folds."""
        self.basis = basis
        self.noise_var = noise_var
        self.settings = settings
        self._lattice = lattice
        self._stats = stats
        self._windows: OrderedDict[WindowKey, HotWindow] = OrderedDict()

    def __iter__(self) -> Iterator[HotWindow]:
        return iter(self._windows.values())

    def items(self) -> list[tuple[WindowKey, HotWindow]]:
        """(key, window) pairs, a copy (windows may be dropped while iterating)."""
        return list(self._windows.items())

    def get(self, key: WindowKey) -> HotWindow | None:
        return self._windows.get(key)

    def drop(self, key: WindowKey) -> None:
        del self._windows[key]

    def use(self, key: WindowKey) -> None:
        """Mark the window as the most recently used."""
        self._windows.move_to_end(key)

    def drop_touching(self, a_lo: int, a_hi: int, b_lo: int, b_hi: int) -> None:
        """Drop every window overlapping the node box [a_lo, a_hi) x [b_lo, b_hi)."""
        for key in [k for k, w in self._windows.items() if w.touches(a_lo, a_hi, b_lo, b_hi)]:
            del self._windows[key]

    def drop_with_pending_removals(self) -> None:
        """Drop every window with a removal still to fold in (a covariance downdate is
        numerically unstable: such a window is rebuilt if it is needed again)."""
        for key in [k for k, w in self._windows.items() if w.pending_s
                    and any((s < 0).any() for s in w.pending_s)]:
            del self._windows[key]

    def build(self, a0: int, b0: int, planned: bool = False) -> HotWindow:
        """A new hot window from (a0, b0): Sigma_W from the band (potrf + potri); with
        `planned`, only its place in the least-recently-used order (see `owner`)."""
        n = self.settings.window
        if planned:
            w = HotWindow(a0, b0, n, np.zeros((0, 0)))
        else:
            w = HotWindow(a0, b0, n, self._covariance(a0, b0))
            self._stats["window_builds"] += 1
        self._windows[(a0, b0)] = w
        while len(self._windows) > self.settings.max_windows:
            self._windows.popitem(last=False)
        return w

    def materialize(self, w: HotWindow) -> None:
        """Compute a planned window's Sigma_W from the band (now)."""
        if not w.built:
            w.sigma = self._covariance(w.a0, w.b0)
            self._stats["window_builds"] += 1

    def _covariance(self, a0: int, b0: int) -> FloatArray:
        """Sigma_W = P_WW^-1 of the window from (a0, b0), from the band (potrf + potri)."""
        n = self.settings.window
        P = self._lattice.precision(a0, b0, n)
        potrf, potri = get_lapack_funcs(("potrf", "potri"), (P,))
        Lc, info = potrf(P, lower=1, overwrite_a=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"window precision not positive definite (info={info})")
        S, info = potri(Lc, lower=1, overwrite_c=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"window inverse failed (info={info})")
        # potri fills the lower triangle: in C order (S.T, no copy for LAPACK's Fortran
        # output) that is the upper one, mirrored onto the lower by one gather (the same
        # values as tril(S) + tril(S, -1).T, ~10x faster at n^2 = 400)
        out = np.ascontiguousarray(S.T)
        lower, upper = _mirror_indices(n * n)
        flat = out.reshape(-1)
        flat[lower] = flat[upper]
        return out

    def owner(self, ia: IntArray, ib: IntArray, now: int = 0) -> HotWindow:
        """The hot window that takes a cluster of points at nodes (ia, ib): one whose inner
        region holds the cluster's centre and whose nodes hold every point's patch; a new one
        centred on the cluster if none does.

        A new window is only planned (`HotWindow.built` False) once `now` (the current
        `update` call) is past `idle_updates`: until its group is applied, any other group's
        point near it drops it (`defer`: a window never used counts as idle), and one that
        no other point comes near sees the same band then as now; so building it when its
        group is applied (`materialize`) gives the same Sigma_W, to the bit, and saves the
        build of a window dropped before use (a third of the builds on `large_area`)."""
        m = self.settings.inner_margin
        pm = self.settings.point_margin
        ca, cb = int(round(float(ia.mean()))), int(round(float(ib.mean())))
        a_min, a_max = int(ia.min()), int(ia.max())
        b_min, b_max = int(ib.min()), int(ib.max())
        for key in reversed(self._windows):
            w = self._windows[key]
            if w.holds(ca, ca, cb, cb, m) and w.holds(a_min, a_max, b_min, b_max, pm):
                self._windows.move_to_end(key)
                return w
        n = self.settings.window
        # a new window's last_used is 0: past idle_updates, `defer` drops it at once
        return self.build(ca - n // 2, cb - n // 2, planned=now > self.settings.idle_updates)

    def fold_pending(self, w: HotWindow) -> None:
        """Fold the observations other windows took since w was last used into Sigma_W."""
        if not w.pending_X:
            return
        assert w.built, "a planned window is dropped, not told, when points come near it"
        X = np.concatenate(w.pending_X)
        s = np.concatenate(w.pending_s)
        w.pending_X, w.pending_s = [], []
        Phi = w.phi(self.basis, X)
        keep = np.any(Phi != 0.0, axis=1)
        if not keep.any():
            return
        Phi, s = Phi[keep], s[keep]
        Z = w.sigma @ Phi.T
        C = Phi @ Z + np.diag(s * self.noise_var)
        G = np.asarray(np.linalg.solve(C, Z.T).T, dtype=np.float64)
        rank_update(w.sigma, G, Z)
        self._stats["folds"] += 1

    def defer(self, w: HotWindow, X: FloatArray, signs: FloatArray, ia: IntArray,
              ib: IntArray, now: int, reach: tuple[int, int, int, int] | None = None) -> bool:
        """Queue observations (at nodes ia, ib) owned by another window for w's covariance;
        False if w should be dropped instead (too many queued, or idle since before `now`,
        the current `update` call). `reach`: the node box (a_lo, a_hi, b_lo, b_hi) the
        points' patches reach, when the caller tells many windows about the same points."""
        if reach is None:
            reach = (int(ia.min()) - HALF, int(ia.max()) + HALF + 1,
                     int(ib.min()) - HALF, int(ib.max()) + HALF + 1)
        if not w.touches(*reach):
            return True  # no point's patch reaches the window
        near = ((ia + HALF >= w.a0) & (ia - HALF < w.a0 + w.n)
                & (ib + HALF >= w.b0) & (ib - HALF < w.b0 + w.n))
        if not near.any():
            return True
        if now - w.last_used > self.settings.idle_updates:
            return False  # a window left behind: rebuilding it if ever needed is cheaper
        assert w.built, "a planned window counts as idle (see `owner`)"
        w.pending_X.append(X[near])
        w.pending_s.append(signs[near])
        return w.n_pending <= self.settings.max_pending

    def memory_bytes(self) -> int:
        return int(sum(w.sigma.nbytes for w in self._windows.values()))


_MIRROR: dict[int, tuple[IntArray, IntArray]] = {}


def _mirror_indices(m: int) -> tuple[IntArray, IntArray]:
    """Flat indices of an m x m C-ordered matrix's strict lower triangle and of the entries
    of its upper triangle that mirror them."""
    hit = _MIRROR.get(m)
    if hit is None:
        r, c = np.tril_indices(m, -1)
        hit = _MIRROR[m] = (r * m + c, c * m + r)
    return hit


def rank_update(S: FloatArray, G: FloatArray, Z: FloatArray) -> None:
    """In place: S -= G Z^T (S symmetric C-contiguous: its transpose view is the F-ordered
    same matrix, so BLAS dgemm updates it without a temporary)."""
    St = S.T
    dgemm(-1.0, G, Z, beta=1.0, c=St, trans_b=1, overwrite_c=1)
