"""The local GP against scikit-learn's exact GP, finite differences, and its own locality.

The large-area accuracy bounds, over the whole map, on the data the mission's maps hold:
mean RMS difference <= 0.005 m and max <= 0.03 m, std within 0.01 m, slope RMS difference
<= 0.01, and an RMS error against the true terrain no more than 5 % above the exact GP's.
The references: sklearn's GaussianProcessRegressor with the same fixed kernel (optimizer=None),
its `alpha_` for the exact gradient of the mean, and the procedural ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF
from sklearn.gaussian_process.kernels import ConstantKernel as C

import sar_viz.estimator.maps as maps_mod
from sar_viz.config import MapConfig, TerrainGPConfig
from sar_viz.estimator.localgp import LocalGP, LocalGPSettings
from sar_viz.estimator.maps import BeliefMap, TerrainMap
from sar_viz.mission import Mission
from sar_viz.scenario import load_scenario
from sar_viz.simulator.world import World, draw_belief_points

ELL, S2, NOISE = 1.75, 0.45**2, 0.02**2


@dataclass
class Exact:
    """sklearn's exact posterior (prior mean m added back) and its analytic mean gradient."""

    model: GaussianProcessRegressor
    X: np.ndarray
    m: float
    ell: float
    s2: float

    @classmethod
    def fit(cls, X, y, ell=ELL, s2=S2, noise=NOISE, prior="data") -> Exact:
        m = float(np.mean(y)) if prior == "data" else float(prior)
        kernel = C(s2, "fixed") * RBF(ell, "fixed")
        gpr = GaussianProcessRegressor(kernel, alpha=noise, optimizer=None, normalize_y=False)
        return cls(gpr.fit(X, y - m), np.asarray(X), m, ell, s2)

    def predict(self, P):
        mu, sd = self.model.predict(P, return_std=True)
        return mu + self.m, sd

    def grad(self, P):
        d = P[:, None, :] - self.X[None, :, :]
        k = self.s2 * np.exp(-np.sum(d**2, axis=2) / (2 * self.ell**2))
        return -np.einsum("pi,pij->pj", k * self.model.alpha_[None, :], d) / self.ell**2


def _compare(mean, std, grad, ex: Exact, P, truth=None) -> dict[str, float]:
    me, se = ex.predict(P)
    ge = ex.grad(P)
    dm = mean - me
    out = {
        "mean_rms": float(np.sqrt(np.mean(dm**2))),
        "mean_max": float(np.abs(dm).max()),
        "std_max": float(np.abs(std - se).max()),
        "slope_rms": float(np.sqrt(np.mean(np.sum((grad - ge) ** 2, axis=1)))),
    }
    if truth is not None:
        out["err_exact"] = float(np.sqrt(np.mean((me - truth) ** 2)))
        out["err_local"] = float(np.sqrt(np.mean((mean - truth) ** 2)))
    return out


def _assert_issue11_bounds(r: dict[str, float]) -> None:
    assert r["mean_rms"] <= 0.005, r
    assert r["mean_max"] <= 0.03, r
    assert r["std_max"] <= 0.01, r
    assert r["slope_rms"] <= 0.01, r
    if "err_exact" in r:
        assert r["err_local"] <= 1.05 * r["err_exact"], r


def _grid(size, step):
    xs = np.arange(0.0, size + 1e-9, step)
    return np.stack(np.meshgrid(xs, xs), axis=-1).reshape(-1, 2)


# ------------------------------------------------------------------------- the lattice model


def test_lattice_kernel_reproduces_the_rbf_kernel():
    gp = LocalGP(ELL, S2, NOISE)
    rng = np.random.default_rng(0)
    A = rng.uniform(-5.0, 25.0, (200, 2))
    B = A + rng.normal(0.0, 2.0, A.shape)
    err = np.abs(gp.lattice_kernel(A, B) - gp.kernel(A, B))
    assert err.max() < 5e-4 * S2  # quadrature and cut-off error, relative to sigma_f^2


def test_bulk_fit_matches_sklearn_and_finite_differences():
    rng = np.random.default_rng(1)
    X = rng.uniform(0.0, 20.0, (400, 2))
    y = 0.5 * np.sin(X[:, 0] / 2.5) + 0.3 * np.cos(X[:, 1] / 3.0) + 0.02 * rng.normal(size=400)
    gp = LocalGP(ELL, S2, NOISE, "data")
    gp.add(X, y)  # one bulk solve (more than `bulk_points`... or an empty model)
    P = rng.uniform(0.0, 20.0, (300, 2))
    mean, var = gp.predict(P)
    r = _compare(mean, np.sqrt(var), gp.grad_mean(P), Exact.fit(X, y), P)
    assert r["mean_max"] < 3e-3 and r["std_max"] < 2e-3 and r["slope_rms"] < 3e-3, r
    h = 1e-5  # the gradient is the exact derivative of the local mean
    fd = np.column_stack([(gp.predict_mean(P + [h, 0]) - gp.predict_mean(P - [h, 0])) / (2 * h),
                          (gp.predict_mean(P + [0, h]) - gp.predict_mean(P - [0, h])) / (2 * h)])
    np.testing.assert_allclose(gp.grad_mean(P), fd, atol=1e-7)


@pytest.mark.parametrize("prior", [0.0, 0.3, "data"])
def test_incremental_updates_remove_and_change_match_sklearn(prior):
    rng = np.random.default_rng(2)
    gp = LocalGP(ELL, S2, NOISE, prior, bounds_m=(0.0, 0.0, 30.0, 30.0))
    X0 = rng.uniform(0.0, 30.0, (60, 2))
    f = lambda Q: 0.4 * np.sin(Q[:, 0] / 2.0) + 0.2 * Q[:, 1] / 10  # noqa: E731
    ids = list(gp.add(X0, f(X0)))
    held = {i: (x, v) for i, x, v in zip(ids, X0, f(X0), strict=True)}
    xs = np.linspace(0.0, 30.0, 31)
    gp.track_grid(xs, xs)
    walk = np.cumsum(rng.normal(0.0, 0.3, (300, 2)), axis=0) + 15.0
    for s in range(0, 300, 3):
        pts = walk[s : s + 3] + rng.normal(0.0, 0.5, (3, 2))
        vals = f(pts) + 0.02 * rng.normal(size=3)
        drop = [ids[j] for j in rng.choice(len(ids), 1)] if s % 30 == 0 else []
        change = [ids[j] for j in rng.choice(len(ids), 1)] if s % 21 == 0 else []
        change = [c for c in change if c not in drop]
        new_v = [held[c][1] + 0.1 for c in change]
        new = gp.update(pts, vals, drop, change, new_v)
        for d in drop:
            ids.remove(d)
            del held[d]
        for c, v in zip(change, new_v, strict=True):
            held[c] = (held[c][0], v)
        for i, x, v in zip(new, pts, vals, strict=True):
            ids.append(int(i))
            held[int(i)] = (x, v)
    X, y = gp.data()
    assert X.shape[0] == len(held)
    ref_X = np.array([held[i][0] for i in sorted(held)])
    ref_y = np.array([held[i][1] for i in sorted(held)])
    order = np.lexsort((X[:, 1], X[:, 0]))
    rorder = np.lexsort((ref_X[:, 1], ref_X[:, 0]))
    np.testing.assert_allclose(X[order], ref_X[rorder])
    np.testing.assert_allclose(y[order], ref_y[rorder])
    ex = Exact.fit(X, y, prior=prior)
    P = np.stack(np.meshgrid(xs, xs), axis=-1).reshape(-1, 2)
    mean, std, gx, gy = gp.grid_products(xs, xs)
    r = _compare(mean.ravel(), std.ravel(), np.column_stack([gx.ravel(), gy.ravel()]), ex, P)
    _assert_issue11_bounds(r)
    _, var = gp.predict(P)  # from scratch: the same within the bounds
    assert np.abs(np.sqrt(var) - ex.predict(P)[1]).max() < 5e-3


def test_queued_changes_enter_within_the_latency_and_data_match_predictions():
    gp = LocalGP(ELL, S2, NOISE, "data", settings=LocalGPSettings(max_latency_updates=3,
                                                                   batch_points=100))
    rng = np.random.default_rng(3)
    gp.add(rng.uniform(0.0, 20.0, (40, 2)), rng.normal(size=40))  # initial set: immediate
    assert gp.n == 40 and gp.n_pending == 0
    gp.add([[5.0, 5.0]], [1.0])
    gp.add([[5.5, 5.0]], [1.0])
    assert gp.n == 40 and gp.n_pending == 2  # queued: not in data() nor in predictions
    X, y = gp.data()
    ex = Exact.fit(X, y)
    P = rng.uniform(0.0, 20.0, (50, 2))
    assert np.abs(gp.predict_mean(P) - ex.predict(P)[0]).max() < 3e-3
    gp.add([[15.0, 15.0]], [0.0])  # the third call: the first two are due
    assert gp.n == 42 and gp.n_pending == 1
    gp.flush()
    assert gp.n == 43 and gp.n_pending == 0


def test_far_data_do_not_change_local_updates():
    """The cost and the result of an update depend on the data near it only."""
    rng = np.random.default_rng(4)
    near0 = rng.uniform(0.0, 15.0, (80, 2))
    far = rng.uniform(60.0, 100.0, (20000, 2))
    a = LocalGP(ELL, S2, NOISE, 0.0, bounds_m=(0.0, 0.0, 100.0, 100.0))
    b = LocalGP(ELL, S2, NOISE, 0.0, bounds_m=(0.0, 0.0, 100.0, 100.0))
    a.add(near0, np.sin(near0[:, 0]))
    b.add(near0, np.sin(near0[:, 0]))
    b.add(far, np.cos(far[:, 1]))  # 20000 points 45+ m away
    P = rng.uniform(3.0, 12.0, (40, 2))
    a.track_points(P)
    b.track_points(P)
    for _ in range(30):
        pts = rng.uniform(5.0, 10.0, (2, 2))
        sa, sb = dict(a.stats), dict(b.stats)
        a.add(pts, np.sin(pts[:, 0]))
        b.add(pts, np.sin(pts[:, 0]))
        assert {k: a.stats[k] - sa[k] for k in sa} == {k: b.stats[k] - sb[k] for k in sb}
    np.testing.assert_allclose(a.predict_mean(P), b.predict_mean(P), atol=1e-12)
    np.testing.assert_allclose(a.points_mean_var(P)[1], b.points_mean_var(P)[1], atol=1e-12)
    mem_a, mem_b = a.memory_bytes(), b.memory_bytes()
    assert mem_a["band"] == mem_b["band"]  # the precision band is sized by the area, not n


def test_the_point_cache_finds_every_point_asked_for_and_adds_each_once():
    """`points_mean_var` over changing, overlapping subsets (repeats, any order): each point's
    row holds that very point, every distinct point gets exactly one row (a dict of (x, y)
    pairs as the reference), and the values are those of a model asked for the points once."""
    rng = np.random.default_rng(11)
    grid = _grid(12.0, 0.75)
    gp = LocalGP(ELL, S2, NOISE, 0.0, bounds_m=(0.0, 0.0, 20.0, 20.0))
    X = rng.uniform(0.0, 12.0, (120, 2))
    gp.add(X, np.sin(X[:, 0]))
    seen: dict[tuple[float, float], None] = {}
    for _ in range(12):
        Q = grid[rng.choice(grid.shape[0], 60)]  # with repeats
        Q = np.vstack([Q, Q[:5], [[0.0, -0.0]]])  # a repeat within the call, and -0.0 == 0.0
        mean, var = gp.points_mean_var(Q)
        t, idx = gp._tracked.points_index(Q)
        np.testing.assert_array_equal(t.xs[idx], Q[:, 0])
        np.testing.assert_array_equal(t.ys[idx], Q[:, 1])
        seen.update({(float(a), float(b)): None for a, b in Q})
        assert t.xs.size == len(seen)
        fresh = LocalGP(ELL, S2, NOISE, 0.0, bounds_m=(0.0, 0.0, 20.0, 20.0))
        fresh.add(X, np.sin(X[:, 0]))
        m2, v2 = fresh.points_mean_var(Q)
        np.testing.assert_allclose(mean, m2, atol=1e-12)
        np.testing.assert_allclose(var, v2, atol=1e-12)


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(ValueError, match="lengthscale"):
        LocalGP(0.0, S2, NOISE)
    with pytest.raises(ValueError, match="prior_mean"):
        LocalGP(ELL, S2, NOISE, "mean")  # type: ignore[arg-type]
    gp = LocalGP(ELL, S2, NOISE)
    with pytest.raises(ValueError, match="y_new must have shape"):
        gp.add([[1.0, 2.0]], [1.0, 2.0])
    with pytest.raises(ValueError, match="unknown ids"):
        gp.remove([7])
    with pytest.raises(ValueError, match="X_new contains NaN"):
        gp.add([[np.nan, 1.0]], [1.0])


# ---------------------------------------------------------- mission data (large-area bounds)


@pytest.fixture(scope="module")
def paper_mission():
    """paper_default, seed 0, run to its end (~170 steps) with local-GP maps (by default a
    20 m map uses the exact GP, see sar_viz.estimator.maps.EXACT_MAX_CELLS)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(maps_mod, "DEFAULT_BACKEND", "local")
        m = Mission(load_scenario("paper_default"), seed=0)
        while m.step_index < 300 and not m.done:
            m.step()
    tm, bm = _mission_maps(m)
    assert isinstance(tm.gp, LocalGP) and isinstance(bm.gp, LocalGP)
    return m


def _mission_maps(m: Mission) -> tuple[TerrainMap, BeliefMap]:
    return m.terrain_map, m.belief_map


def _belief_exact(bm: BeliefMap, X, b) -> Exact:
    c = bm.cfg
    return Exact.fit(X, b, ell=c.lengthscale_m, s2=c.signal_std**2, noise=c.noise_std**2,
                     prior=0.0)


def _map_products(tm, P):
    mean, std = tm.predict(P)
    return mean, std, tm.gradient(P)


def test_paper_default_terrain_map_matches_sklearn(paper_mission):
    tm, _ = _mission_maps(paper_mission)
    tm.gp.flush()
    X, z = tm.data()
    assert X.shape[0] > 400  # the initial 40 plus what the robots sensed
    P = _grid(20.0, 0.25)
    truth = paper_mission.world.terrain.elevation(P)
    r = _compare(*_map_products(tm, P), Exact.fit(X, z), P, truth)
    _assert_issue11_bounds(r)


def test_paper_default_belief_map_matches_sklearn(paper_mission):
    _, bm = _mission_maps(paper_mission)
    bm.gp.flush()
    X, b = bm.data()
    P = _grid(20.0, 0.25)
    mean, std = bm.predict(P)
    ex = _belief_exact(bm, X, b)
    r = _compare(mean, std, bm.gp.grad_mean(P), ex, P)
    _assert_issue11_bounds(r)
    # the tracked candidate scores (what the auction reads) too
    cand = paper_mission.candidates()
    me, se = ex.predict(cand)
    np.testing.assert_allclose(bm.ucb(cand, 3.0), me + 3.0 * se, atol=0.03)


def large_area_maps(steps: int) -> tuple[TerrainMap, BeliefMap, World]:
    """large_area's maps fed like the mission feeds them: the initial data, then per step the
    six bipeds walking to random targets (terrain: 3 samples within 1.5 m; "no subject": 6
    within 1 m), six quadrotors searching at 0.6 m a step ("no subject": 6 within 2 m), two of
    them instead mapping terrain (6 samples within 3 m) while orbiting a slowly moving pair."""
    sc = load_scenario("large_area")
    rng = np.random.default_rng(0)
    points = draw_belief_points(sc, rng)
    world = World(sc, points, rng)
    tm = TerrainMap(sc.terrain_gp, sc.map)
    tm.initialize(*world.initial_terrain_data(rng))
    bm = BeliefMap(sc.belief, sc.map, points, rng)
    assert isinstance(tm.gp, LocalGP) and isinstance(bm.gp, LocalGP)  # 100 m: local by default
    size = np.asarray(sc.map.size_m)
    robots = [(r.kind, np.array(r.start[:2], dtype=float)) for r in sc.robots]
    goals = [rng.uniform(5.0, 60.0, 2) for _ in robots]
    centre = np.array([20.0, 20.0])
    for t in range(steps):
        xs, zs, clear = [], [], []
        for i, (kind, pos) in enumerate(robots):
            speed = 0.16 if kind == "biped" else 0.6
            d = goals[i] - pos
            if np.linalg.norm(d) < 0.5:
                goals[i] = rng.uniform(0.0, size)
            else:
                pos += d / np.linalg.norm(d) * min(speed, float(np.linalg.norm(d)))
            if kind == "biped":
                x, z = world.sense_terrain(pos, kind, rng)
                xs.append(x)
                zs.append(z)
            clear.append(world.no_subject_samples(pos, kind, rng))
        centre += 0.16 * np.array([0.6, 0.8])
        for q in range(2):
            ang = 0.2 * t + np.pi * q
            x, z = world.sense_terrain(centre + 3.0 * np.array([np.cos(ang), np.sin(ang)]),
                                       "quadrotor", rng)
            xs.append(x)
            zs.append(z)
        tm.add_samples(np.concatenate(xs), np.concatenate(zs))
        bm.add_no_subject(np.concatenate(clear))
    tm.gp.flush()
    bm.gp.flush()
    return tm, bm, world


@pytest.fixture(scope="module")
def large_maps():
    return large_area_maps(150)


def test_large_area_terrain_map_matches_sklearn(large_maps):
    tm, _, world = large_maps
    X, z = tm.data()
    assert X.shape[0] > 1500
    P = _grid(100.0, 2.0)
    truth = world.terrain.elevation(P)
    r = _compare(*_map_products(tm, P), Exact.fit(X, z), P, truth)
    _assert_issue11_bounds(r)


def test_large_area_belief_map_matches_sklearn(large_maps):
    _, bm, _ = large_maps
    X, b = bm.data()
    assert X.shape[0] > 1500
    P = _grid(100.0, 2.0)
    mean, std = bm.predict(P)
    ex = _belief_exact(bm, X, b)
    _assert_issue11_bounds(_compare(mean, std, bm.gp.grad_mean(P), ex, P))


def test_large_area_mission_maps_match_sklearn():
    """The maps a real large_area mission builds (every robot mapping, batched regions, no
    window refreshes: `maps.LOCAL_MAP_SETTINGS`), against the exact GP on the same data."""
    m = Mission(load_scenario("large_area"), seed=0)
    for _ in range(120):
        m.step()
    tm, bm = _mission_maps(m)
    assert tm.gp.settings == maps_mod.LOCAL_MAP_SETTINGS
    tm.gp.flush()
    bm.gp.flush()
    P = _grid(100.0, 2.5)
    X, z = tm.data()
    assert X.shape[0] > 3000
    _assert_issue11_bounds(_compare(*_map_products(tm, P), Exact.fit(X, z), P,
                                    m.world.terrain.elevation(P)))
    Xb, b = bm.data()
    mean, std = bm.predict(P)
    _assert_issue11_bounds(_compare(mean, std, bm.gp.grad_mean(P), _belief_exact(bm, Xb, b), P))


def test_large_area_scenario_scales_paper_default():
    sc = load_scenario("large_area")
    assert sc.map.size_m == (100.0, 100.0)
    assert len(sc.robots_of("biped")) == 6 and len(sc.robots_of("quadrotor")) == 6
    assert sorted(s.formula for s in sc.subjects) == ["S1"] * 3 + ["S2"] * 3
    assert sc.terrain_gp.n_initial_samples == 1000 and sc.assignment.n_candidates == 2500
    starts = np.array([r.start[:2] for r in sc.robots_of("biped")])
    d = np.linalg.norm(starts[:, None] - starts[None], axis=2)
    assert d[np.triu_indices(len(starts), 1)].min() >= sc.mpc.d_lower_m - sc.mpc.eps_m
    assert np.linalg.norm(np.asarray(sc.map.rescue_xy_m) - starts.mean(axis=0)) > 130.0


def test_map_memory_is_bounded_by_the_area():
    cfg = replace(TerrainGPConfig(), n_initial_samples=0)
    tm = TerrainMap(cfg, MapConfig(size_m=(40.0, 40.0), rescue_xy_m=(39.0, 39.0)))
    assert isinstance(tm.gp, LocalGP)
    rng = np.random.default_rng(5)
    tm.add_samples(rng.uniform(0.0, 40.0, (400, 2)), rng.normal(size=400))
    before = tm.gp.memory_bytes()
    xy = rng.uniform(0.0, 40.0, (20000, 2))
    tm.add_samples(xy, rng.normal(size=20000))
    after = tm.gp.memory_bytes()
    assert tm.n <= tm.max_points == 6400
    assert after["band"] == before["band"] and after["mu"] == before["mu"]
    assert after["data"] < 200 * tm.max_points


def test_the_precision_band_is_phi_transpose_phi_over_the_noise():
    """The band's tile-wise dense products against the definition P = I + Phi^T Phi / s_n^2,
    Phi built point by point from the basis functions, after adding points that straddle the
    tiles and removing some of them again."""
    from sar_viz.estimator.localgp.basis import HALF, LatticeBasis
    from sar_viz.estimator.localgp.lattice import BAND_TILE, Lattice

    basis = LatticeBasis(lengthscale=1.75, signal_var=0.8, h=0.6 * 1.75)
    noise = 0.01
    lat = Lattice(basis, noise, 1, (0.0, 0.0, 60.0, 60.0), 12)
    rng = np.random.default_rng(3)
    # around a tile corner, so the points fall in four tiles, plus a far-away cluster
    corner = BAND_TILE * 2 * basis.h
    X = np.vstack([rng.uniform(corner - 6.0, corner + 6.0, (70, 2)),
                   rng.uniform(50.0, 54.0, (5, 2))])
    lat.band_update(X, 1.0)
    removed = X[::4]
    lat.band_update(removed, -1.0)
    kept = np.delete(X, np.s_[::4], axis=0)
    for lo_m, hi_m in ((corner - 6.0, corner + 6.0), (50.0, 54.0)):
        a0 = int(np.floor(lo_m / basis.h)) - HALF - 2
        n = int(np.ceil(hi_m / basis.h)) + HALF + 3 - a0
        # P[u, v] between two of the window's nodes needs only the bumps on its nodes
        phi = basis.window_phi(a0, a0, n, kept)
        want = np.eye(n * n) + phi.T @ phi / noise
        got = lat.precision(a0, a0, n)
        assert np.count_nonzero(np.abs(want - np.eye(n * n)) > 1e-3) > 1000
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.abs(want).max())


def _window_covariance_reference(gp: LocalGP, w) -> np.ndarray:
    """P_WW^-1 with P_WW = I + Phi_W^T Phi_W / s_n^2 from the data the store holds, Phi built
    point by point from the basis functions (not from the band)."""
    X, _ = gp.data()
    phi = gp.basis.window_phi(w.a0, w.b0, w.n, X)
    return np.linalg.inv(np.eye(w.n * w.n) + phi.T @ phi / gp.noise_var)


def test_a_planned_window_dropped_before_use_is_built_once_with_the_right_covariance():
    """Two footprints in one update, after `idle_updates` calls: the second one's new window
    is planned, dropped when the first footprint's points land next to it, and built once
    when its own points are applied (two builds, not three). Every hot window's covariance
    is then the inverse of the precision of the data held, built point by point."""
    gp = LocalGP(ELL, S2, NOISE, 0.0, bounds_m=(0.0, 0.0, 40.0, 40.0))
    rng = np.random.default_rng(5)
    X0 = rng.uniform(0.0, 40.0, (80, 2))
    gp.add(X0, np.sin(X0[:, 0] / 3.0))  # an initial set: bulk, no hot window
    for _ in range(gp.settings.idle_updates + 1):
        gp.update(np.zeros((0, 2)), np.zeros(0), [])
    a = np.array([10.0, 20.0]) + rng.uniform(-1.0, 1.0, (6, 2))
    b = np.array([16.0, 20.0]) + rng.uniform(-1.0, 1.0, (6, 2))
    before = gp.stats["window_builds"]
    gp.add(np.vstack([a, b]), np.zeros(12))
    assert gp.stats["window_builds"] - before == 2
    windows = list(gp._windows)
    assert len(windows) == 2 and all(w.built for w in windows)
    for w in windows:
        gp._windows.fold_pending(w)
        ref = _window_covariance_reference(gp, w)
        np.testing.assert_allclose(w.sigma, ref, rtol=0, atol=1e-10 * np.abs(ref).max())
    # more footprints along a walk: windows planned, used, told of their neighbours' points
    for s in range(12):
        c = np.array([10.0 + 0.8 * s, 20.0 + 0.3 * s])
        gp.add(c + rng.uniform(-1.0, 1.0, (5, 2)), np.zeros(5))
    for w in list(gp._windows):
        assert w.built
        gp._windows.fold_pending(w)
        ref = _window_covariance_reference(gp, w)
        np.testing.assert_allclose(w.sigma, ref, rtol=0, atol=1e-9 * np.abs(ref).max())


def test_tracked_sets_reusing_window_factors_stay_phi_transpose_mu():
    """Tracked grids and points reuse their axis factors against a hot window over its many
    updates: their mean and gradient stay phi^T mu computed afresh from the weights, and
    their variance the one from scratch within the local GP's bounds."""
    gp = LocalGP(ELL, S2, NOISE, "data", bounds_m=(0.0, 0.0, 30.0, 30.0))
    rng = np.random.default_rng(6)
    X0 = rng.uniform(0.0, 30.0, (60, 2))
    f = lambda Q: 0.4 * np.sin(Q[:, 0] / 2.0) + 0.2 * Q[:, 1] / 10  # noqa: E731
    gp.add(X0, f(X0))
    xs = np.linspace(0.0, 30.0, 41)
    gp.track_grid(xs, xs)
    P = rng.uniform(5.0, 25.0, (50, 2))
    gp.track_points(P)
    walk = np.cumsum(rng.normal(0.0, 0.25, (120, 2)), axis=0) + 15.0
    for s in range(0, 120, 2):
        pts = walk[s : s + 2] + rng.normal(0.0, 0.4, (2, 2))
        gp.add(pts, f(pts))
    grid = gp._tracked.grid(xs, xs)
    pset = gp._tracked.track_points(P)
    assert grid is not None and grid.grid_factors and pset.point_factors
    # the factors were reused: fewer distinct window sides than window updates
    assert len(grid.grid_factors) < gp.stats["kalman_updates"]
    fg, gxg, gyg = gp._lattice.field_on_grid(xs, xs)
    np.testing.assert_allclose(grid.f, fg, rtol=0, atol=1e-12)
    np.testing.assert_allclose(grid.gx, gxg, rtol=0, atol=1e-11)
    np.testing.assert_allclose(grid.gy, gyg, rtol=0, atol=1e-11)
    fp, gxp, gyp = gp._lattice.field_at_points(P, deriv=True)
    np.testing.assert_allclose(pset.f, fp, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pset.gx, gxp, rtol=0, atol=1e-11)
    np.testing.assert_allclose(pset.gy, gyp, rtol=0, atol=1e-11)
    G = np.stack(np.meshgrid(xs, xs), axis=-1).reshape(-1, 2)
    _, var_scratch = gp.predict(G)
    assert np.abs(np.sqrt(np.maximum(grid.var.ravel(), 0)) - np.sqrt(var_scratch)).max() < 5e-3
    _, var_p = gp.predict(P)
    assert np.abs(np.sqrt(np.maximum(pset.var, 0)) - np.sqrt(var_p)).max() < 5e-3


def test_a_built_window_covariance_is_the_symmetric_inverse_of_its_precision():
    """potri's triangle mirrored by index: exactly symmetric, C-ordered, and numpy's inverse
    of the precision gathered from the band (and of I + Phi^T Phi / s_n^2 point by point)."""
    gp = LocalGP(ELL, S2, NOISE, 0.0, bounds_m=(0.0, 0.0, 30.0, 30.0))
    rng = np.random.default_rng(7)
    X0 = rng.uniform(0.0, 30.0, (150, 2))
    gp.add(X0, np.cos(X0[:, 1] / 2.0))
    w = gp._windows.build(4, 6)
    assert w.built and w.sigma.flags["C_CONTIGUOUS"]
    assert np.array_equal(w.sigma, w.sigma.T)
    P = gp._lattice.precision(4, 6, w.n)
    ref = np.linalg.inv(P)
    np.testing.assert_allclose(w.sigma, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    ref2 = _window_covariance_reference(gp, w)
    np.testing.assert_allclose(w.sigma, ref2, rtol=0, atol=1e-10 * np.abs(ref2).max())


def test_a_window_precision_is_fortran_ordered_with_the_same_entries():
    """P_WW comes in Fortran order (factored in place by LAPACK) and holds, entry by entry,
    I + Phi^T Phi / s_n^2 built point by point."""
    gp = LocalGP(ELL, S2, NOISE, 0.0, bounds_m=(0.0, 0.0, 30.0, 30.0))
    rng = np.random.default_rng(8)
    X0 = rng.uniform(0.0, 30.0, (120, 2))
    gp.add(X0, np.sin(X0[:, 1]))
    n = gp.settings.window
    P = gp._lattice.precision(3, 5, n)
    assert P.flags["F_CONTIGUOUS"] and P.shape == (n * n, n * n)
    phi = gp.basis.window_phi(3, 5, n, gp.data()[0])
    want = np.eye(n * n) + phi.T @ phi / gp.noise_var
    np.testing.assert_allclose(P, want, rtol=0, atol=1e-9 * np.abs(want).max())
