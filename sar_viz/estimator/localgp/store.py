"""The local GP's data store: the processed observations, found by id and by place.

Observations live in square buckets of 4 l (growable arrays, swap-remove), so the data near a
window or a tile are read from the few buckets covering it, whatever the number of data.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sar_viz.estimator.localgp.basis import HALF, LatticeBasis

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

BUCKET_LENGTHSCALES = 4.0
"""Side of a bucket of the data store, in lengthscales."""


class _Bucket:
    """The data in one square of the data store (growable arrays, swap-remove)."""

    __slots__ = ("X", "y", "ids", "n")

    def __init__(self) -> None:
        self.X = np.zeros((16, 2))
        self.y = np.zeros(16)
        self.ids = np.zeros(16, dtype=np.int64)
        self.n = 0

    def extend(self, X: FloatArray, y: FloatArray, ids: IntArray) -> int:
        """Append entries (the capacity doubled until they fit); returns the first one's
        position."""
        first, m = self.n, y.size
        cap = self.y.size
        while first + m > cap:
            cap *= 2
        if cap > self.y.size:
            grow = cap - self.y.size
            self.X = np.concatenate([self.X, np.zeros((grow, 2))])
            self.y = np.concatenate([self.y, np.zeros(grow)])
            self.ids = np.concatenate([self.ids, np.zeros(grow, dtype=np.int64)])
        self.X[first : first + m] = X
        self.y[first : first + m] = y
        self.ids[first : first + m] = ids
        self.n = first + m
        return first

    def pop(self, pos: int) -> int | None:
        """Remove the entry at pos; returns the id moved into pos (or None)."""
        last = self.n - 1
        self.n = last
        if pos == last:
            return None
        self.X[pos], self.y[pos], self.ids[pos] = self.X[last], self.y[last], self.ids[last]
        return int(self.ids[pos])


class DataStore:
    """The observations the model holds (processed changes only), with their ids."""

    def __init__(self, basis: LatticeBasis) -> None:
        """`basis` places a datum's patch on the lattice (`data_touching`)."""
        self.basis = basis
        self.n = 0
        """Number of observations held."""
        self.sum_y = 0.0
        """Sum of their targets (the data prior mean is sum_y / n)."""
        self._next_id = 0
        self._bucket_m = BUCKET_LENGTHSCALES * basis.lengthscale
        self._buckets: dict[tuple[int, int], _Bucket] = {}
        self._where: dict[int, tuple[tuple[int, int], int]] = {}

    def holds(self, i: int) -> bool:
        """The observation with id i is in the store."""
        return i in self._where

    def all(self) -> tuple[FloatArray, FloatArray, IntArray]:
        """(X (n, 2), y (n,), ids (n,)): copies, bucket order."""
        bs = [b for b in self._buckets.values() if b.n]
        if not bs:
            return np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.int64)
        return (np.concatenate([b.X[: b.n] for b in bs]), np.concatenate([b.y[: b.n] for b in bs]),
                np.concatenate([b.ids[: b.n] for b in bs]))

    def reserve_ids(self, k: int) -> IntArray:
        """Ids for k new observations (never reused)."""
        ids = np.arange(self._next_id, self._next_id + k, dtype=np.int64)
        self._next_id += k
        return ids

    def lookup(self, i: int) -> tuple[FloatArray, float]:
        """(position (2,), target) of the observation with id i."""
        key, pos = self._where[i]
        bk = self._buckets[key]
        return bk.X[pos].copy(), float(bk.y[pos])

    def apply(self, X: FloatArray, y: FloatArray, ids: IntArray,
              signs: FloatArray) -> FloatArray:
        """Apply changes (sign -1 remove, 0 new target, +1 add); returns the old targets of
        changed points (zeros for the others)."""
        old = np.zeros(y.shape)
        rem, chg, add = signs < 0, signs == 0, signs > 0
        if rem.any():
            self._delete(ids[rem])
        for j in np.flatnonzero(chg):
            key, pos = self._where[int(ids[j])]
            bk = self._buckets[key]
            old[j] = bk.y[pos]
            self.sum_y += float(y[j] - bk.y[pos])
            bk.y[pos] = y[j]
        if add.any():
            self._append(X[add], y[add], ids[add])
        return old

    def _append(self, X: FloatArray, y: FloatArray, ids: IntArray) -> None:
        # per bucket at once, each bucket's points in their order: the same arrays and
        # positions as pushing them one by one
        cells = np.floor(X / self._bucket_m).astype(np.int64)
        order = np.lexsort((cells[:, 1], cells[:, 0]))  # stable: keeps the order within
        cuts = np.flatnonzero(np.any(np.diff(cells[order], axis=0) != 0, axis=1)) + 1
        # buckets taken in the order of their first point: new ones are made in the order
        # one-by-one pushes made them (`all` reads them in that order)
        for part in sorted(np.split(order, cuts), key=lambda p: int(p[0])):
            key = (int(cells[part[0], 0]), int(cells[part[0], 1]))
            bk = self._buckets.get(key)
            if bk is None:
                bk = self._buckets[key] = _Bucket()
            first = bk.extend(X[part], y[part], ids[part])
            for pos, i in enumerate(ids[part].tolist(), start=first):
                self._where[i] = (key, pos)
        self.n += X.shape[0]
        self.sum_y += float(y.sum())

    def _delete(self, ids: IntArray) -> None:
        for i in ids:
            key, pos = self._where.pop(int(i))
            bk = self._buckets[key]
            self.sum_y -= float(bk.y[pos])
            moved = bk.pop(pos)
            if moved is not None:
                self._where[moved] = (key, pos)
            self.n -= 1
        if self.n == 0:
            self.sum_y = 0.0

    def in_box(self, x0: float, y0: float, x1: float, y1: float
               ) -> tuple[FloatArray, FloatArray]:
        """(X, y) of the data inside [x0, x1] x [y0, y1] (from the buckets covering it)."""
        b = self._bucket_m
        xs: list[FloatArray] = []
        ys: list[FloatArray] = []
        for bx in range(int(math.floor(x0 / b)), int(math.floor(x1 / b)) + 1):
            for by in range(int(math.floor(y0 / b)), int(math.floor(y1 / b)) + 1):
                bk = self._buckets.get((bx, by))
                if bk is not None and bk.n:
                    xs.append(bk.X[: bk.n])
                    ys.append(bk.y[: bk.n])
        if not xs:
            return np.zeros((0, 2)), np.zeros(0)
        X, y = np.concatenate(xs), np.concatenate(ys)
        ok = (X[:, 0] >= x0) & (X[:, 0] <= x1) & (X[:, 1] >= y0) & (X[:, 1] <= y1)
        return X[ok], y[ok]

    def touching(self, a_lo: int, a_hi: int, b_lo: int, b_hi: int
                 ) -> tuple[FloatArray, FloatArray]:
        """(X, y) of the data whose patch overlaps the nodes [a_lo, a_hi) x [b_lo, b_hi)."""
        h = self.basis.h
        X, y = self.in_box((a_lo - HALF - 0.5) * h, (b_lo - HALF - 0.5) * h,
                           (a_hi - 1 + HALF + 0.5) * h, (b_hi - 1 + HALF + 0.5) * h)
        if X.shape[0]:
            na = self.basis.node(X[:, 0])
            nb = self.basis.node(X[:, 1])
            ok = ((na + HALF >= a_lo) & (na - HALF < a_hi)
                  & (nb + HALF >= b_lo) & (nb - HALF < b_hi))
            X, y = X[ok], y[ok]
        return X, y

    def memory_bytes(self) -> int:
        """Bytes of the buckets plus an estimate of the id index."""
        return int(sum(b.X.nbytes + b.y.nbytes + b.ids.nbytes
                       for b in self._buckets.values())) + 120 * len(self._where)
