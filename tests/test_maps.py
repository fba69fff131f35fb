"""Terrain and belief maps: cell bounding, slopes, belief data, grids."""

from __future__ import annotations

import numpy as np
import pytest

from sar_viz.config import BeliefConfig, BeliefPointConfig, MapConfig, TerrainGPConfig
from sar_viz.gp import GaussianProcess
from sar_viz.maps import BeliefMap, TerrainMap

MAP = MapConfig(size_m=(20.0, 20.0))


def _terrain(xy):
    return 0.4 * np.sin(xy[:, 0] / 2.0) * np.cos(xy[:, 1] / 3.0) + 0.02 * xy[:, 0]


def _batch_like(tm: TerrainMap) -> GaussianProcess:
    g = tm.gp
    return GaussianProcess(g.lengthscale, g.signal_var, g.noise_var, prior_mean="data").fit(
        g.X, g.y
    )


def test_terrain_data_bounded_newest_wins_and_replacement_is_exact():
    cfg = TerrainGPConfig(cell_m=2.0, display_grid=12, cell_policy="newest")
    tm = TerrainMap(cfg, MAP)
    rng = np.random.default_rng(0)
    assert tm.max_points == 100
    v0 = tm.version
    for _ in range(30):
        xy = rng.uniform(0.0, 20.0, (25, 2))
        tm.add_samples(xy, _terrain(xy) + 0.01 * rng.normal(size=25))
        assert tm.n <= tm.max_points
    assert tm.version == v0 + 30
    # newest wins: a sample in an occupied cell replaces it, inside one batch the last one wins
    xy = np.array([[5.3, 7.9], [5.1, 7.2], [5.9, 6.1]])  # all in cell (2, 3)
    tm.add_samples(xy, [1.0, 2.0, 3.0])
    cells = np.floor(tm.gp.X / cfg.cell_m).astype(int)
    in_cell = np.flatnonzero((cells[:, 0] == 2) & (cells[:, 1] == 3))
    assert in_cell.size == 1
    np.testing.assert_allclose(tm.gp.X[in_cell[0]], xy[2])
    assert tm.gp.y[in_cell[0]] == 3.0
    assert len({tuple(c) for c in cells}) == tm.n  # one point per cell
    # after many replacements the incremental GP equals a batch fit of the retained data
    ref = _batch_like(tm)
    P = rng.uniform(0.0, 20.0, (50, 2))
    np.testing.assert_allclose(tm.elevation(P)[0], ref.predict(P)[0], atol=1e-9)
    np.testing.assert_allclose(tm.elevation(P)[1] ** 2, ref.predict(P)[1], atol=1e-9)
    np.testing.assert_allclose(tm.gradient(P), ref.grad_mean(P), atol=1e-9)
    assert ref.mean_value == pytest.approx(tm.gp.y.mean())  # prior mean = data mean


def test_terrain_grid_cached_by_version_and_matches_pointwise():
    tm = TerrainMap(TerrainGPConfig(cell_m=0.5, display_grid=15), MAP)
    rng = np.random.default_rng(1)
    xy = rng.uniform(0.0, 20.0, (40, 2))
    tm.initialize(xy, _terrain(xy))
    g1 = tm.grid()
    assert tm.grid() is g1  # cached while nothing changed
    xy2 = rng.uniform(8.0, 12.0, (30, 2))
    tm.add_samples(xy2, _terrain(xy2))
    g2 = tm.grid()
    assert g2 is not g1 and g2.version == tm.version
    assert g2.mean.shape == (15, 15)
    P = np.stack(np.meshgrid(g2.xs, g2.ys), axis=-1).reshape(-1, 2)
    mean, std = tm.elevation(P)
    np.testing.assert_allclose(g2.mean.ravel(), mean, atol=1e-9)
    np.testing.assert_allclose(g2.std.ravel(), std, atol=1e-7)
    np.testing.assert_allclose(g2.slope_mag.ravel(), tm.slope_magnitude(P), atol=1e-9)
    assert g2.std.mean() < g1.std.mean()  # sensing reduces uncertainty


def test_sagittal_and_lateral_slopes_are_directional_derivatives():
    tm = TerrainMap(TerrainGPConfig(), MAP)
    rng = np.random.default_rng(2)
    xy = rng.uniform(0.0, 20.0, (120, 2))
    tm.add_samples(xy, _terrain(xy))
    P = rng.uniform(2.0, 18.0, (20, 2))
    th = rng.uniform(-np.pi, np.pi, 20)
    sag, lat = tm.slopes(P, th)
    h = 1e-5

    def ddir(angle):
        d = np.stack([np.cos(angle), np.sin(angle)], axis=1) * h
        return (tm.elevation(P + d)[0] - tm.elevation(P - d)[0]) / (2 * h)

    np.testing.assert_allclose(sag, ddir(th), atol=1e-7)
    np.testing.assert_allclose(lat, ddir(th + np.pi / 2), atol=1e-7)
    s1, l1 = tm.slopes(P[:1], 0.3)  # scalar heading broadcasts
    assert s1.shape == l1.shape == (1,)


def test_hyperparameter_fit_on_initial_data_when_asked():
    rng = np.random.default_rng(3)
    xy = rng.uniform(0.0, 20.0, (40, 2))
    tm = TerrainMap(TerrainGPConfig(fit_hyperparameters=True), MAP)
    tm.initialize(xy, _terrain(xy))
    fixed = GaussianProcess(1.75, 0.45**2, 0.02**2, prior_mean="data").fit(tm.gp.X, tm.gp.y)
    assert tm.gp.lengthscale != 1.75
    assert tm.gp.log_marginal_likelihood() > fixed.log_marginal_likelihood()


def _belief(**kw) -> tuple[BeliefMap, BeliefConfig]:
    pts = (
        BeliefPointConfig(position_m=(5.0, 5.0), confidence_m=1.5),
        BeliefPointConfig(position_m=(14.0, 12.0), confidence_m=2.5),
    )
    cfg = BeliefConfig(points=pts, **kw)
    return BeliefMap(cfg, MAP, cfg.points, np.random.default_rng(4), display_grid=21), cfg


def test_belief_initial_data_follow_the_formula():
    bm, cfg = _belief()
    xy, t = bm.initial_xy, bm.initial_target
    assert xy.shape == (2 * cfg.samples_per_point, 2)
    for i, bp in enumerate(cfg.points):
        blk = slice(i * cfg.samples_per_point, (i + 1) * cfg.samples_per_point)
        p, c = np.asarray(bp.position_m), bp.confidence_m
        d2 = np.sum((xy[blk] - p) ** 2, axis=1)
        np.testing.assert_allclose(t[blk], np.exp(-d2 / (2 * c**2)))
        # the samples really spread like N(p, c^2 I): their mean is near p
        assert np.linalg.norm(xy[blk].mean(axis=0) - p) < 3 * c / np.sqrt(cfg.samples_per_point)
    # the GP holds exactly these data (one per cell, so possibly fewer)
    assert 0 < bm.n <= xy.shape[0]
    for x, y in zip(bm.gp.X, bm.gp.y, strict=True):
        j = np.flatnonzero(np.all(xy == x, axis=1))[-1]
        assert y == t[j]
    assert bm.gp.mean_value == 0.0


def test_no_subject_lowers_belief_and_replaces_cells():
    bm, cfg = _belief()
    p = np.array([[5.0, 5.0]])
    before = bm.mean_std(p)[0][0]
    v = bm.version
    rng = np.random.default_rng(5)
    ring = p + rng.uniform(-1.0, 1.0, (30, 2))
    bm.add_no_subject(ring)
    assert bm.version == v + 1
    after = bm.mean_std(p)[0][0]
    assert after < before - 0.2
    cells = np.floor(bm.gp.X / cfg.cell_m).astype(int)
    assert len({tuple(c) for c in cells}) == bm.n  # still one point per cell
    for c in {tuple(c) for c in np.floor(ring / cfg.cell_m).astype(int)}:
        j = np.flatnonzero(np.all(cells == c, axis=1))
        assert j.size == 1 and bm.gp.y[j[0]] == 0.0  # the no-subject sample replaced it


def test_ucb_is_mean_plus_alpha_std_and_grid_matches():
    bm, _ = _belief()
    P = np.random.default_rng(6).uniform(0.0, 20.0, (25, 2))
    mean, std = bm.mean_std(P)
    sigma_f = BeliefConfig().signal_std
    ref = GaussianProcess(2.0, sigma_f**2, 0.01, prior_mean=0.0).fit(bm.gp.X, bm.gp.y)
    m_ref, v_ref = ref.predict(P)
    np.testing.assert_allclose(mean, m_ref, atol=1e-9)
    np.testing.assert_allclose(std**2, v_ref, atol=1e-9)
    np.testing.assert_allclose(bm.ucb(P, 3.0), mean + 3.0 * std)
    g = bm.grid()
    assert bm.grid() is g and g.mean.shape == (21, 21)
    G = np.stack(np.meshgrid(g.xs, g.ys), axis=-1).reshape(-1, 2)
    np.testing.assert_allclose(g.mean.ravel(), bm.mean_std(G)[0], atol=1e-9)


def test_elevation_mean_equals_the_mean_of_elevation():
    tm = TerrainMap(TerrainGPConfig(), MAP)
    rng = np.random.default_rng(5)
    xy = rng.uniform(0.0, 20.0, (60, 2))
    tm.initialize(xy, _terrain(xy))
    P = rng.uniform(0.0, 20.0, (25, 2))
    np.testing.assert_allclose(tm.elevation_mean(P), tm.elevation(P)[0], atol=1e-12)
