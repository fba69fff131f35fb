"""Terrain and belief maps: cell bounding, slopes, belief data, grids, tiles, averages.

The maps use the local GP (sar_viz.estimator.localgp); its accuracy against the exact GP on mission
data is tested in tests/test_localgp.py. Here the references are the exact GP on the map's own data
(`data()`), finite differences, and the formulas of the paper / SPEC.
"""

from __future__ import annotations

import numpy as np
import pytest

import sar_viz.estimator.maps as maps_mod
from sar_viz.config import BeliefConfig, BeliefPointConfig, MapConfig, TerrainGPConfig
from sar_viz.estimator.gp import GaussianProcess
from sar_viz.estimator.localgp import LocalGP, LocalGPSettings
from sar_viz.estimator.maps import EXACT_MAX_CELLS, TILE_M, BeliefMap, ExactBackend, TerrainMap

MAP = MapConfig(size_m=(20.0, 20.0))
BACKENDS = ["exact", "local"]
"""The maps' behaviour must not depend on the GP behind them: every test runs on both."""


BATCHED_SETTINGS = maps_mod.LOCAL_MAP_SETTINGS
"""What large maps use: batched regions (tested by the `test_batched_*` tests below)."""


@pytest.fixture(autouse=True)
def _immediate_local_maps(monkeypatch):
    """These tests state the maps' behaviour for samples that enter at once."""
    monkeypatch.setattr(maps_mod, "LOCAL_MAP_SETTINGS", LocalGPSettings())


@pytest.fixture
def batched(monkeypatch):
    """Local maps as large maps build them (runs after the autouse fixture above)."""
    monkeypatch.setattr(maps_mod, "LOCAL_MAP_SETTINGS", BATCHED_SETTINGS)
    return BATCHED_SETTINGS


def _terrain(xy):
    return 0.4 * np.sin(xy[:, 0] / 2.0) * np.cos(xy[:, 1] / 3.0) + 0.02 * xy[:, 0]


def _exact(tm: TerrainMap) -> GaussianProcess:
    g = tm.gp
    X, y = tm.data()
    return GaussianProcess(g.lengthscale, g.signal_var, g.noise_var, prior_mean="data").fit(X, y)


@pytest.mark.parametrize("backend", BACKENDS)
def test_terrain_data_bounded_newest_wins_and_matches_the_exact_gp(backend):
    cfg = TerrainGPConfig(cell_m=2.0, display_grid=12, cell_policy="newest")
    tm = TerrainMap(cfg, MAP, backend=backend)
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
    X, z = tm.data()
    cells = np.floor(X / cfg.cell_m).astype(int)
    in_cell = np.flatnonzero((cells[:, 0] == 2) & (cells[:, 1] == 3))
    assert in_cell.size == 1
    np.testing.assert_allclose(X[in_cell[0]], xy[2])
    assert z[in_cell[0]] == 3.0
    assert len({tuple(c) for c in cells}) == tm.n  # one point per cell
    # after many replacements the local GP still matches the exact GP on the retained data
    ref = _exact(tm)
    P = rng.uniform(0.0, 20.0, (50, 2))
    np.testing.assert_allclose(tm.elevation(P)[0], ref.predict(P)[0], atol=5e-3)
    np.testing.assert_allclose(tm.elevation(P)[1], np.sqrt(ref.predict(P)[1]), atol=5e-3)
    np.testing.assert_allclose(tm.gradient(P), ref.grad_mean(P), atol=1e-2)  # slopes up to 4
    assert ref.mean_value == pytest.approx(tm.gp.mean_value)  # prior mean = data mean


@pytest.mark.parametrize("backend", BACKENDS)
def test_terrain_first_policy_keeps_the_first_sample(backend):
    tm = TerrainMap(TerrainGPConfig(cell_m=0.5), MAP, backend=backend)
    tm.add_samples([[3.1, 3.1]], [0.5])
    v = tm.version
    tm.add_samples([[3.2, 3.3]], [0.9])  # same cell: dropped, nothing changes
    assert tm.version == v and tm.n == 1
    X, z = tm.data()
    np.testing.assert_allclose(X, [[3.1, 3.1]])
    assert z[0] == 0.5


@pytest.mark.parametrize("backend", BACKENDS)
def test_terrain_grid_cached_by_version_and_matches_pointwise(backend):
    tm = TerrainMap(TerrainGPConfig(cell_m=0.5, display_grid=15), MAP, backend=backend)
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
    # the grid's mean is the same model evaluated separably; its std is tracked incrementally
    # while `elevation` computes it from scratch from the data near each point
    np.testing.assert_allclose(g2.mean.ravel(), mean, atol=1e-9)
    np.testing.assert_allclose(g2.std.ravel(), std, atol=3e-3)
    np.testing.assert_allclose(g2.slope_mag.ravel(), tm.slope_magnitude(P), atol=1e-9)
    ref = _exact(tm)
    np.testing.assert_allclose(g2.std.ravel(), np.sqrt(ref.predict(P)[1]), atol=3e-3)
    assert g2.std.mean() < g1.std.mean()  # sensing reduces uncertainty


@pytest.mark.parametrize("backend", BACKENDS)
def test_sagittal_and_lateral_slopes_are_directional_derivatives(backend):
    tm = TerrainMap(TerrainGPConfig(), MAP, backend=backend)
    rng = np.random.default_rng(2)
    xy = rng.uniform(0.0, 20.0, (120, 2))
    tm.add_samples(xy, _terrain(xy))
    P = rng.uniform(2.0, 18.0, (20, 2))
    th = rng.uniform(-np.pi, np.pi, 20)
    sag, lat = tm.slopes(P, th)
    h = 1e-5

    def ddir(angle):
        d = np.stack([np.cos(angle), np.sin(angle)], axis=1) * h
        return (tm.elevation_mean(P + d) - tm.elevation_mean(P - d)) / (2 * h)

    np.testing.assert_allclose(sag, ddir(th), atol=1e-7)
    np.testing.assert_allclose(lat, ddir(th + np.pi / 2), atol=1e-7)
    s1, l1 = tm.slopes(P[:1], 0.3)  # scalar heading broadcasts
    assert s1.shape == l1.shape == (1,)


@pytest.mark.parametrize("backend", BACKENDS)
def test_slope_lookup_interpolates_the_gradient_grid_and_follows_updates(backend):
    tm = TerrainMap(TerrainGPConfig(), MAP, backend=backend)
    rng = np.random.default_rng(7)
    xy = rng.uniform(0.0, 20.0, (200, 2))
    tm.initialize(xy, _terrain(xy))
    P = rng.uniform(1.0, 19.0, (300, 2))
    np.testing.assert_allclose(tm.slope_magnitude_lookup(P), tm.slope_magnitude(P), atol=0.01)
    more = rng.uniform(4.0, 8.0, (60, 2))
    tm.add_samples(more, _terrain(more) + 0.3)  # a new bump: the lookup must see it
    near = rng.uniform(4.0, 8.0, (100, 2))
    np.testing.assert_allclose(tm.slope_magnitude_lookup(near), tm.slope_magnitude(near),
                               atol=0.02)


@pytest.mark.parametrize("backend", BACKENDS)
def test_hyperparameter_fit_on_initial_data_when_asked(backend):
    rng = np.random.default_rng(3)
    xy = rng.uniform(0.0, 20.0, (40, 2))
    tm = TerrainMap(TerrainGPConfig(fit_hyperparameters=True), MAP, backend=backend)
    tm.initialize(xy, _terrain(xy))
    X, z = tm.data()
    fixed = GaussianProcess(1.75, 0.45**2, 0.02**2, prior_mean="data").fit(X, z)
    fitted = GaussianProcess(tm.gp.lengthscale, tm.gp.signal_var, tm.gp.noise_var,
                             prior_mean="data").fit(X, z)
    assert tm.gp.lengthscale != 1.75
    assert fitted.log_marginal_likelihood() > fixed.log_marginal_likelihood()
    P = rng.uniform(0.0, 20.0, (30, 2))
    np.testing.assert_allclose(tm.elevation_mean(P), fitted.predict_mean(P), atol=5e-3)


@pytest.mark.parametrize("backend", BACKENDS)
def test_average_std_defaults_to_cell_centres_and_falls_with_sensing(backend):
    tm = TerrainMap(TerrainGPConfig(), MAP, backend=backend)
    rng = np.random.default_rng(8)
    xy = rng.uniform(0.0, 20.0, (40, 2))
    tm.initialize(xy, _terrain(xy))
    xs = (np.arange(40) + 0.5) * 0.5
    a0 = tm.average_std()
    ref = _exact(tm)
    _, std, _, _ = ref.grid_products(xs, xs)
    assert a0 == pytest.approx(float(std.mean()), abs=1e-3)
    assert tm.average_std(xs, xs) == pytest.approx(a0, abs=1e-12)  # the same grid
    path = np.column_stack([np.linspace(2, 18, 200), np.full(200, 10.0)])
    tm.add_samples(path + rng.uniform(-1, 1, (200, 2)), _terrain(path))
    assert tm.average_std() < a0 - 0.01


@pytest.mark.parametrize("backend", BACKENDS)
def test_tiles_publish_only_what_changed(backend):
    tm = TerrainMap(TerrainGPConfig(), MAP, backend=backend)
    rng = np.random.default_rng(9)
    xy = rng.uniform(0.0, 20.0, (40, 2))
    tm.initialize(xy, _terrain(xy))
    tiles = tm.tile_ids
    assert len(tiles) == int(20 / TILE_M) ** 2
    assert sorted(tm.changed_tiles(-1)) == sorted(tiles)  # a new viewer gets every tile
    v = tm.version
    assert tm.changed_tiles(v) == []
    t = tm.tile_grid((0, 0))
    assert t.xs[0] == 0.0 and t.xs[-1] == TILE_M and t.mean.shape == (t.ys.size, t.xs.size)
    # the tile's products are the map's (within the publishing tolerance of 1 mm)
    P = np.stack(np.meshgrid(t.xs, t.ys), axis=-1).reshape(-1, 2)
    np.testing.assert_allclose(t.mean.ravel(), tm.elevation_mean(P), atol=1e-3)
    np.testing.assert_allclose(t.std.ravel(), tm.elevation(P)[1], atol=4e-3)
    # new samples move the data mean (the terrain's prior mean), so unexplored tiles shift a
    # little too; they are republished once that exceeds the 1 mm tolerance
    corner = rng.uniform(0.5, 3.0, (30, 2))
    tm.add_samples(corner, _terrain(corner))
    assert (0, 0) in set(tm.changed_tiles(v))
    assert tm.tile_grid((0, 0)).version == tm.version
    with pytest.raises(ValueError, match="outside"):
        tm.tile_grid((9, 9))


@pytest.mark.parametrize("backend", BACKENDS)
def test_belief_tiles_change_only_near_new_samples(backend):
    bm, _ = _belief(backend)
    assert len(bm.changed_tiles(-1)) == 16
    v = bm.version
    bm.add_no_subject(np.random.default_rng(3).uniform(4.0, 6.0, (20, 2)))  # near (5, 5)
    changed = set(bm.changed_tiles(v))
    assert (1, 1) in changed  # the tile [5, 10] x [5, 10] touches the samples
    # every tile, republished or not, shows the current belief within the 1 mm tolerance
    # (clearing a blob of height ~1 moves the mean ~1 mm up to ~14 m away: the RBF GP rings)
    for tile in bm.tile_ids:
        t = bm.tile_grid(tile)
        P = np.stack(np.meshgrid(t.xs, t.ys), axis=-1).reshape(-1, 2)
        assert np.abs(t.mean.ravel() - bm.gp.predict_mean(P)).max() <= 1e-3 + 1e-9
        assert (t.version > v) == (tile in changed)
    if backend == "local":
        assert (3, 3) not in changed and len(changed) < 16


def _belief_exact(bm: BeliefMap, X, y) -> GaussianProcess:
    c = bm.cfg
    return GaussianProcess(c.lengthscale_m, c.signal_std**2, c.noise_std**2,
                           prior_mean=0.0).fit(X, y)


def _belief(backend: str = "local", **kw) -> tuple[BeliefMap, BeliefConfig]:
    pts = (
        BeliefPointConfig(position_m=(5.0, 5.0), confidence_m=1.5),
        BeliefPointConfig(position_m=(14.0, 12.0), confidence_m=2.5),
    )
    cfg = BeliefConfig(points=pts, **kw)
    return BeliefMap(cfg, MAP, cfg.points, np.random.default_rng(4), display_grid=21,
                     backend=backend), cfg


@pytest.mark.parametrize("backend", BACKENDS)
def test_belief_initial_data_follow_the_formula(backend):
    bm, cfg = _belief(backend)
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
    X, y = bm.data()
    assert 0 < bm.n <= xy.shape[0] and X.shape[0] == bm.n
    for x, v in zip(X, y, strict=True):
        j = np.flatnonzero(np.all(xy == x, axis=1))
        # one batch: a new cell takes its newest sample (position and value)
        cell = np.floor(x / cfg.cell_m)
        same = np.flatnonzero(np.all(np.floor(xy / cfg.cell_m) == cell, axis=1))
        assert j.size == 1 and j[0] == same[-1] and v == t[same[-1]]
    assert bm.gp.mean_value == 0.0


@pytest.mark.parametrize("backend", BACKENDS)
def test_no_subject_lowers_belief_and_replaces_cell_values(backend):
    bm, cfg = _belief(backend)
    p = np.array([[5.0, 5.0]])
    before = bm.mean_std(p)[0][0]
    v = bm.version
    rng = np.random.default_rng(5)
    ring = p + rng.uniform(-1.0, 1.0, (30, 2))
    bm.add_no_subject(ring)
    assert bm.version == v + 1
    after = bm.mean_std(p)[0][0]
    assert after < before - 0.2
    X, y = bm.data()
    cells = np.floor(X / cfg.cell_m).astype(int)
    assert len({tuple(c) for c in cells}) == bm.n  # still one point per cell
    for c in {tuple(c) for c in np.floor(ring / cfg.cell_m).astype(int)}:
        j = np.flatnonzero(np.all(cells == c, axis=1))
        assert j.size == 1 and y[j[0]] == 0.0  # the no-subject value replaced it
    v = bm.version
    bm.add_no_subject(ring)  # the same "no subject" again: nothing changes
    assert bm.version == v


@pytest.mark.parametrize("backend", BACKENDS)
def test_ucb_is_mean_plus_alpha_std_and_matches_the_exact_gp(backend):
    bm, _ = _belief(backend)
    P = np.random.default_rng(6).uniform(0.0, 20.0, (25, 2))
    mean, std = bm.mean_std(P)
    X, y = bm.data()
    ref = _belief_exact(bm, X, y)
    m_ref, v_ref = ref.predict(P)
    np.testing.assert_allclose(mean, m_ref, atol=3e-3)
    np.testing.assert_allclose(std, np.sqrt(v_ref), atol=3e-3)
    np.testing.assert_allclose(bm.ucb(P, 3.0), mean + 3.0 * std, atol=1e-2)
    bm.add_no_subject(P[:5])  # the tracked candidate set follows the update
    m2, v2 = _belief_exact(bm, *bm.data()).predict(P)
    np.testing.assert_allclose(bm.ucb(P, 3.0), m2 + 3.0 * np.sqrt(v2), atol=1e-2)
    g = bm.grid()
    assert bm.grid() is g and g.mean.shape == (21, 21)
    G = np.stack(np.meshgrid(g.xs, g.ys), axis=-1).reshape(-1, 2)
    np.testing.assert_allclose(g.mean.ravel(), bm.mean_std(G)[0], atol=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
def test_average_belief_is_the_grid_mean_of_the_belief(backend):
    bm, _ = _belief(backend)
    xs = (np.arange(40) + 0.5) * 0.5
    X, y = bm.data()
    ref = _belief_exact(bm, X, y)
    expect = float(ref.grid_mean_grad(xs, xs)[0].mean())
    assert bm.average_mean() == pytest.approx(expect, abs=1e-3)
    assert bm.average_mean(xs, xs) == pytest.approx(expect, abs=1e-3)
    a0 = bm.average_mean()
    bm.add_no_subject(np.random.default_rng(1).uniform(3.0, 7.0, (80, 2)))
    assert bm.average_mean() < a0


@pytest.mark.parametrize("backend", BACKENDS)
def test_elevation_mean_equals_the_mean_of_elevation(backend):
    tm = TerrainMap(TerrainGPConfig(), MAP, backend=backend)
    rng = np.random.default_rng(5)
    xy = rng.uniform(0.0, 20.0, (60, 2))
    tm.initialize(xy, _terrain(xy))
    P = rng.uniform(0.0, 20.0, (25, 2))
    np.testing.assert_allclose(tm.elevation_mean(P), tm.elevation(P)[0], atol=1e-12)
    np.testing.assert_allclose(tm.predict(P)[0], tm.elevation(P)[0], atol=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
def test_bad_samples_raise_clear_errors(backend):
    """(Only the local GP refuses points far outside the map: it keeps a lattice over it.)"""
    tm = TerrainMap(TerrainGPConfig(), MAP, backend=backend)
    with pytest.raises(ValueError, match="values must have shape"):
        tm.add_samples([[1.0, 1.0]], [1.0, 2.0])
    with pytest.raises(ValueError, match="NaN"):
        tm.add_samples([[1.0, 1.0]], [np.nan])
    with pytest.raises(ValueError, match="shape"):
        tm.add_samples([[1.0, 1.0, 1.0]], [1.0])
    if backend == "local":
        with pytest.raises(ValueError, match="far outside the map"):
            tm.add_samples([[1e6, 1.0]], [1.0])


def test_small_maps_use_the_exact_gp_large_ones_the_local_gp():
    assert isinstance(TerrainMap(TerrainGPConfig(), MAP).gp, ExactBackend)  # 1600 cells
    side = float(np.sqrt(EXACT_MAX_CELLS) * 0.5) + 1.0
    big = MapConfig(size_m=(side, side), rescue_xy_m=(1.0, 1.0))
    assert isinstance(TerrainMap(TerrainGPConfig(), big).gp, LocalGP)
    with pytest.raises(ValueError, match="backend"):
        TerrainMap(TerrainGPConfig(), MAP, backend="fast")


@pytest.mark.parametrize("backend", BACKENDS)
def test_gradient_grid_equals_the_pointwise_gradient(backend):
    """The MPC's terrain windows read `gradient_grid` (separable on the exact GP)."""
    tm = TerrainMap(TerrainGPConfig(), MAP, backend=backend)
    rng = np.random.default_rng(3)
    xy = rng.uniform(0.0, 20.0, (200, 2))
    tm.initialize(xy, _terrain(xy))
    xs, ys = 3.0 + 0.5 * np.arange(11), 12.0 + 0.5 * np.arange(9)
    gx, gy = tm.gradient_grid(xs, ys)
    X, Y = np.meshgrid(xs, ys)
    g = tm.gradient(np.stack([X.ravel(), Y.ravel()], axis=-1))
    assert gx.shape == gy.shape == (9, 11)
    np.testing.assert_allclose(gx.ravel(), g[:, 0], atol=1e-9)
    np.testing.assert_allclose(gy.ravel(), g[:, 1], atol=1e-9)


# ------------------------------------------------------------- batched local maps (large maps)


def _batched_terrain(policy: str = "first", cell_m: float = 0.5) -> TerrainMap:
    return TerrainMap(TerrainGPConfig(cell_m=cell_m, cell_policy=policy), MAP, backend="local")


def test_batched_samples_enter_within_the_latency_even_when_nothing_new_arrives(batched):
    lat = batched.max_latency_updates
    assert lat > 1  # large maps batch (the point of these tests)
    tm = _batched_terrain()
    rng = np.random.default_rng(1)
    xy = rng.uniform(0.0, 20.0, (40, 2))
    tm.initialize(xy, _terrain(xy))  # an initial data set enters at once (bulk solve)
    assert tm.n == 40 and tm.gp.n_pending == 0
    v = tm.version
    new = np.array([[6.1, 6.2], [6.6, 6.9], [7.3, 6.4]])
    tm.add_samples(new, _terrain(new))
    assert tm.gp.n_pending == 3 and tm.n == 40 and tm.version == v  # queued, not yet visible
    # data() and the predictions describe the same (processed) data meanwhile
    ref = _exact(tm)
    P = rng.uniform(0.0, 20.0, (30, 2))
    np.testing.assert_allclose(tm.elevation(P)[0], ref.predict(P)[0], atol=5e-3)
    for _ in range(lat - 1):  # steps that sense nothing new (a robot standing still)
        tm.add_samples(np.zeros((0, 2)), np.zeros(0))
    assert tm.gp.n_pending == 0 and tm.n == 43 and tm.version == v + 1
    assert (1, 1) in set(tm.changed_tiles(v))  # the tiles follow the batch when it enters
    ref = _exact(tm)
    np.testing.assert_allclose(tm.elevation(P)[0], ref.predict(P)[0], atol=5e-3)


def test_batched_region_enters_at_once_when_it_holds_enough_samples(batched):
    tm = _batched_terrain(cell_m=0.25)
    rng = np.random.default_rng(2)
    xy = rng.uniform(0.0, 20.0, (40, 2))
    tm.initialize(xy, _terrain(xy))
    k = batched.batch_points
    g = 10.1 + 0.3 * np.arange(6)  # 36 distinct cells inside one region (nodes 10-11)
    burst = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    assert burst.shape[0] >= k
    tm.add_samples(burst[: k - 1], _terrain(burst[: k - 1]))
    assert tm.n == 40 and tm.gp.n_pending == k - 1  # fewer than a batch: waits
    tm.add_samples(burst[k - 1 :], _terrain(burst[k - 1 :]))
    assert tm.n == 40 + burst.shape[0] and tm.gp.n_pending == 0  # a full batch: enters


def test_batched_replacements_never_hold_more_points_than_cells(batched):
    """A replaced cell's removal enters at once, its new sample maybe later (in another
    region's batch): the model never holds two points of one cell."""
    tm = _batched_terrain(policy="newest", cell_m=2.0)
    rng = np.random.default_rng(3)
    xy = rng.uniform(0.0, 20.0, (60, 2))
    tm.initialize(xy, _terrain(xy))
    for _ in range(40):
        xy = rng.uniform(0.0, 20.0, (7, 2))
        tm.add_samples(xy, _terrain(xy) + 0.01 * rng.normal(size=7))
        X, _ = tm.data()
        cells = {tuple(c) for c in np.floor(X / 2.0).astype(int)}
        assert len(cells) == X.shape[0] == tm.n <= tm.max_points
    tm.gp.flush()
    ref = _exact(tm)
    P = rng.uniform(0.0, 20.0, (40, 2))
    np.testing.assert_allclose(tm.elevation(P)[0], ref.predict(P)[0], atol=5e-3)


def test_batched_belief_changes_of_queued_cells_keep_the_newest_value(batched):
    bm, cfg = _belief("local")
    n0 = bm.n
    cell = np.array([[15.2, 3.3]])
    bm.add_no_subject(cell)  # queued
    bm.add_no_subject(cell + 0.05)  # the same cell again while queued: one point, value 0
    lat = batched.max_latency_updates
    for _ in range(lat):
        bm.add_no_subject(np.zeros((0, 2)))
    X, b = bm.data()
    assert bm.n == X.shape[0] == n0 + 1 and bm.gp.n_pending == 0
    ref = _belief_exact(bm, X, b)
    P = np.random.default_rng(5).uniform(0.0, 20.0, (40, 2))
    np.testing.assert_allclose(bm.predict(P)[0], ref.predict(P)[0], atol=5e-3)
