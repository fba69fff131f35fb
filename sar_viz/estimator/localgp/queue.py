"""The update queue: changes wait here and enter the model region by region.

A change (an addition, a removal, a new target) is queued when it is made and handed to the
window solver once its region (a square of a window's inner size) is due: it holds a change
older than `max_latency_updates` calls, or at least `batch_points` changes. Removals are due at
once (a cell's replacement may sit in another region: the model must never hold both). Batching
a region's changes makes each window update cheaper per change (`LocalGPSettings`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sar_viz.estimator.localgp.basis import LatticeBasis
from sar_viz.estimator.localgp.settings import LocalGPSettings
from sar_viz.estimator.localgp.store import DataStore

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

BULK_INTO_EMPTY = 20
"""A batch of more than this many points into an empty model (an initial data set) is bulk."""


@dataclass(frozen=True)
class Batch:
    """Changes due to enter the model: removals, then target changes, then additions."""

    X: FloatArray
    """Positions (k, 2)."""
    y: FloatArray
    """Targets (k,) (the new ones for target changes, the old ones for removals)."""
    ids: IntArray
    """Ids (k,)."""
    signs: FloatArray
    """-1 removal, 0 target change, +1 addition (k,), sorted."""
    bulk: bool
    """Solve by Gauss-Seidel sweeps over windows tiling the batch instead of hot-window
    updates (a large batch, or an initial data set)."""


class UpdateQueue:
    """Queued changes, and the count of `update` calls that ages them."""

    def __init__(self, basis: LatticeBasis, settings: LocalGPSettings, store: DataStore) -> None:
        """`basis` places a change in its region; `store` knows which ids the model holds
        (and gives a queued target change its position)."""
        self.basis = basis
        self.settings = settings
        self._store = store
        self.updates = 0
        """`update` calls so far (the clock of the latency)."""
        self._X = np.zeros((0, 2))
        self._y = np.zeros(0)
        self._id = np.zeros(0, dtype=np.int64)
        self._s = np.zeros(0)
        self._t = np.zeros(0, dtype=np.int64)

    @property
    def size(self) -> int:
        """Changes queued."""
        return int(self._id.size)

    def tick(self) -> None:
        """One more `update` call."""
        self.updates += 1

    def queued_additions(self) -> set[int]:
        """Ids of the additions still queued (not in the model yet)."""
        return set(int(i) for i, sg in zip(self._id, self._s, strict=True) if sg > 0)

    def change_targets(self, cid: IntArray, cy: FloatArray, queued_add: set[int]) -> None:
        """Queue new targets `cy` for the observations `cid` (a queued addition just takes
        its new target; a queued target change of the same id is replaced)."""
        for i, v in zip(cid, cy, strict=True):
            if int(i) in queued_add:  # not in the model yet: change the queued target
                self._y[(self._id == i) & (self._s > 0)] = v
            else:
                stale = (self._id == i) & (self._s == 0)
                if stale.any():
                    self._keep(~stale)
                x, _ = self._store.lookup(int(i))
                self._push(x[None, :], np.array([v]), np.array([i]), np.zeros(1))

    def remove_and_add(self, rid: IntArray, Xn: FloatArray, yn: FloatArray,
                       queued_add: set[int]) -> IntArray:
        """Queue the removal of `rid` and the addition of (Xn, yn); returns the new ids."""
        cancel = [int(i) for i in rid if int(i) in queued_add]
        if cancel:  # a queued point replaced before it entered the model: just drop it
            keep = ~np.isin(self._id, cancel)
            self._keep(keep)
        model_rid = np.array([int(i) for i in rid if self._store.holds(int(i))], dtype=np.int64)
        stale = np.isin(self._id, model_rid) & (self._s == 0)
        if stale.any():  # a queued target change of a point removed now
            self._keep(~stale)
        old = [self._store.lookup(int(i)) for i in model_rid]
        Xr = np.array([o[0] for o in old]).reshape(-1, 2)
        yr = np.array([o[1] for o in old], dtype=float)
        new_ids = self._store.reserve_ids(Xn.shape[0])
        self._push(Xr, yr, model_rid, -np.ones(model_rid.size))
        self._push(Xn, yn, new_ids, np.ones(Xn.shape[0]))
        return new_ids

    def _push(self, X: FloatArray, y: FloatArray, ids: IntArray, signs: FloatArray) -> None:
        if X.shape[0] == 0:
            return
        self._X = np.concatenate([self._X, X])
        self._y = np.concatenate([self._y, y])
        self._id = np.concatenate([self._id, ids])
        self._s = np.concatenate([self._s, signs])
        self._t = np.concatenate([self._t, np.full(X.shape[0], self.updates)])

    def _keep(self, keep: NDArray[np.bool_]) -> None:
        self._X, self._y = self._X[keep], self._y[keep]
        self._id, self._s, self._t = self._id[keep], self._s[keep], self._t[keep]

    def take_due(self, force: bool) -> Batch | None:
        """Dequeue the changes due: all of them if forced, too many, or the model is empty
        (an initial data set: one bulk solve); otherwise the regions holding a change older
        than `max_latency_updates` calls or at least `batch_points` changes. None if none."""
        m = self._id.size
        if m == 0:
            return None
        st = self.settings
        bulk = m > st.bulk_points or (self._store.n == 0 and m > BULK_INTO_EMPTY)
        if force or bulk:
            ready = np.ones(m, dtype=bool)
        else:
            inner = st.window - 2 * st.inner_margin
            ka = self.basis.node(self._X[:, 0]) // inner
            kb = self.basis.node(self._X[:, 1]) // inner
            key = ka * 1_000_003 + kb
            # removals enter at once (the cell's replacement may sit in another region: the
            # model must never hold both), so a map never holds more points than cells
            ready = self._s < 0
            for k in np.unique(key):
                grp = key == k
                if (grp.sum() >= st.batch_points
                        or self.updates - int(self._t[grp].min()) >= st.max_latency_updates - 1):
                    ready |= grp
            if not ready.any():
                return None
        X, y, ids, signs = self._X[ready], self._y[ready], self._id[ready], self._s[ready]
        self._keep(~ready)
        order = np.argsort(signs, kind="stable")  # removals, target changes, additions
        return Batch(X[order], y[order], ids[order], signs[order], bulk)
