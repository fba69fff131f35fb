"""The precision band's update: one dense product per lattice tile (`Lattice.band_update`)
against the former one slice add per point (kept here as the reference). Medians of 15 calls.

    python studies/speed26/band_update.py
"""

import time

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from sar_viz.estimator.localgp.basis import BAND, PATCH, STENCIL_WIDTH, LatticeBasis
from sar_viz.estimator.localgp.lattice import Lattice


def per_point_update(lat: Lattice, X: np.ndarray, sign: float) -> None:
    """The former `band_update`: the 11 x 11 x 11 x 21 stencil added point by point."""
    b = lat.basis
    ia, ex = b.patch(X[:, 0])
    ib, ey = b.patch(X[:, 1])
    lat.ensure(int(ia.min()) - BAND, int(ia.max()) + PATCH + BAND,
               int(ib.min()) - BAND, int(ib.max()) + PATCH + BAND)
    scale = sign * b.c**2 / lat.noise_var
    for s0 in range(0, X.shape[0], 64):
        sl = slice(s0, s0 + 64)
        k = ex[sl].shape[0]
        pad = np.zeros((k, PATCH + BAND, PATCH + 2 * BAND))
        phi = ex[sl, :, None] * ey[sl, None, :]
        pad[:, :PATCH, BAND:BAND + PATCH] = phi
        view = sliding_window_view(pad, (BAND + 1, STENCIL_WIDTH), axis=(1, 2))
        V = scale * phi[:, :, :, None, None] * view
        for i in range(k):
            a, c = int(ia[s0 + i]) - lat.a0, int(ib[s0 + i]) - lat.b0
            lat.band[a:a + PATCH, c:c + PATCH] += V[i]


def main() -> None:
    basis = LatticeBasis(1.75, 1.0, 0.6 * 1.75)
    rng = np.random.default_rng(0)
    for k, span in [(32, 8.0), (8, 8.0), (4, 3.0), (64, 20.0), (200, 40.0)]:
        X = rng.uniform(30, 30 + span, (k, 2))
        res = {}
        for name in ("per point", "dense"):
            lat = Lattice(basis, 0.01, 1, (0, 0, 100, 100), 12)
            update = lat.band_update if name == "dense" else (
                lambda X, s, lat=lat: per_point_update(lat, X, s))
            times = []
            for _ in range(15):
                t0 = time.perf_counter()
                update(X, 1.0)
                times.append(time.perf_counter() - t0)
            res[name] = (1e3 * float(np.median(times)), lat.band.copy())
        diff = float(np.max(np.abs(res["dense"][1] - res["per point"][1])))
        scale = float(np.max(np.abs(res["per point"][1])))
        print(f"{k:4d} points over {span:4.0f} m: per point {res['per point'][0]:6.2f} ms, "
              f"dense {res['dense'][0]:6.2f} ms; max difference {diff / scale:.1e} relative")


if __name__ == "__main__":
    main()
