"""Ground truth and sensors, against finite differences, brute force and sample statistics."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sar_viz.config import (
    BeliefPointConfig,
    HillConfig,
    MapConfig,
    RidgeConfig,
    SubjectConfig,
    TerrainConfig,
)
from sar_viz.scenario import load_scenario
from sar_viz.simulator.world import (
    BELIEF_MARGIN_FRACTION,
    ProceduralTerrain,
    World,
    draw_belief_points,
    draw_subject_positions,
)

MAP = MapConfig(size_m=(20.0, 20.0), rescue_xy_m=(19.0, 19.0))
FLAT = TerrainConfig(tilt=(0.0, 0.0), n_random_hills=0, n_random_ridges=0)


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper_default")


def test_gradient_matches_central_differences(paper):
    rough = dataclasses.replace(paper.terrain, n_random_ridges=3, seed=3)
    terrain = ProceduralTerrain(rough, paper.map)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1.0, 21.0, (400, 2))
    # points right at and around ridge ends and on spines, where the projection switches
    for r in terrain.ridges:
        pts = np.vstack(
            [
                pts,
                np.array(r.start_m) + rng.normal(0, 0.3, (20, 2)),
                np.array(r.end_m) + rng.normal(0, 0.3, (20, 2)),
            ]
        )
    h = 1e-6
    fd = np.stack(
        [
            (terrain.elevation(pts + [h, 0]) - terrain.elevation(pts - [h, 0])) / (2 * h),
            (terrain.elevation(pts + [0, h]) - terrain.elevation(pts - [0, h])) / (2 * h),
        ],
        axis=1,
    )
    np.testing.assert_allclose(terrain.gradient(pts), fd, atol=1e-6)
    assert np.abs(fd).max() > 0.1  # the test sees real slopes


def test_elevation_matches_brute_force_reference():
    """One hill and one ridge against a direct formula (ridge distance by a dense spine)."""
    hill = HillConfig(center_m=(5.0, 6.0), height_m=0.8, width_m=1.5)
    ridge = RidgeConfig(start_m=(2.0, 15.0), end_m=(15.0, 12.0), height_m=0.6, width_m=1.1)
    cfg = dataclasses.replace(FLAT, base_m=0.3, tilt=(0.02, -0.01), hills=(hill,), ridges=(ridge,))
    terrain = ProceduralTerrain(cfg, MAP)
    pts = np.random.default_rng(1).uniform(0, 20, (300, 2))
    spine = np.linspace(ridge.start_m, ridge.end_m, 4001)
    d_ridge = np.min(np.linalg.norm(pts[:, None, :] - spine[None], axis=2), axis=1)
    d_hill = np.linalg.norm(pts - hill.center_m, axis=1)
    ref = (
        0.3
        + 0.02 * pts[:, 0]
        - 0.01 * pts[:, 1]
        + 0.8 * np.exp(-(d_hill**2) / (2 * 1.5**2))
        + 0.6 * np.exp(-(d_ridge**2) / (2 * 1.1**2))
    )
    np.testing.assert_allclose(terrain.elevation(pts), ref, atol=1e-5)


def test_explicit_hills_and_ridges_are_where_configured():
    hill = HillConfig(center_m=(5.0, 5.0), height_m=1.2, width_m=2.0)
    pit = HillConfig(center_m=(15.0, 5.0), height_m=-0.7, width_m=1.0)
    ridge = RidgeConfig(start_m=(3.0, 15.0), end_m=(17.0, 15.0), height_m=0.5, width_m=1.0)
    terrain = ProceduralTerrain(dataclasses.replace(FLAT, hills=(hill, pit), ridges=(ridge,)), MAP)
    z = terrain.elevation([[5, 5], [15, 5], [10, 15], [10, 16], [3, 15], [18, 10]])
    np.testing.assert_allclose(z, [1.2, -0.7, 0.5, 0.5 * np.exp(-0.5), 0.5, 0.0], atol=1e-3)
    # a peak is a stationary point
    np.testing.assert_allclose(terrain.gradient([[5.0, 5.0], [15.0, 5.0]]), 0.0, atol=1e-4)


def test_random_features_are_seeded_inside_the_map_and_in_range():
    cfg = TerrainConfig(n_random_hills=30, n_random_ridges=5, seed=42)
    a = ProceduralTerrain(cfg, MAP)
    b = ProceduralTerrain(cfg, MAP)
    pts = np.random.default_rng(2).uniform(0, 20, (100, 2))
    np.testing.assert_array_equal(a.elevation(pts), b.elevation(pts))
    other = ProceduralTerrain(dataclasses.replace(cfg, seed=43), MAP)
    assert np.abs(other.elevation(pts) - a.elevation(pts)).max() > 0.1
    assert len(a.hills) == 30 and len(a.ridges) == 5
    for h in a.hills:
        assert 0 <= h.center_m[0] <= 20 and 0 <= h.center_m[1] <= 20
        assert cfg.hill_height_m[0] <= h.height_m <= cfg.hill_height_m[1]
        assert cfg.hill_width_m[0] <= h.width_m <= cfg.hill_width_m[1]
    for r in a.ridges:
        assert all(0 <= v <= 20 for v in r.start_m + r.end_m)
        assert cfg.ridge_height_m[0] <= r.height_m <= cfg.ridge_height_m[1]
    # adding random ridges does not move the random hills (independent streams)
    fewer = ProceduralTerrain(dataclasses.replace(cfg, n_random_ridges=0), MAP)
    assert fewer.hills == a.hills


def test_grid_orientation_and_shapes(paper):
    terrain = ProceduralTerrain(paper.terrain, paper.map)
    xs, ys = np.linspace(0, 20, 7), np.linspace(0, 20, 5)
    grid = terrain.grid(xs, ys)
    assert grid.shape == (5, 7)
    assert grid[3, 2] == pytest.approx(float(terrain.elevation([xs[2], ys[3]])))
    assert terrain.gradient(np.zeros((4, 3, 2))).shape == (4, 3, 2)


def test_bundled_terrain_slopes_stay_below_the_limit_except_rugged():
    """Untraversable ground (O_E2) is only meant to appear in `rugged`."""
    xs = np.linspace(0, 1, 121)
    for name in ("paper_default", "windy", "tiny", "large_team", "rugged"):
        s = load_scenario(name)
        t = ProceduralTerrain(s.terrain, s.map)
        gx, gy = np.meshgrid(xs * s.map.size_m[0], xs * s.map.size_m[1])
        slope = np.linalg.norm(t.gradient(np.stack([gx, gy], -1)), axis=-1)
        steep = slope.max() > s.environment.slope_limit
        assert steep == (name == "rugged"), (name, slope.max())


# --- belief points and subjects ----------------------------------------------------------------


def test_draw_belief_points_random_and_explicit(paper):
    pts = draw_belief_points(paper, np.random.default_rng(0))
    assert len(pts) == 4
    margin = BELIEF_MARGIN_FRACTION * 20.0
    for p in pts:
        assert margin <= p.position_m[0] <= 20 - margin and margin <= p.position_m[1] <= 20 - margin
        assert 1.0 <= p.confidence_m <= 3.0
    assert draw_belief_points(paper, np.random.default_rng(0)) == pts
    assert draw_belief_points(paper, np.random.default_rng(1)) != pts
    windy = load_scenario("windy")
    assert draw_belief_points(windy, np.random.default_rng(0)) == windy.belief.points


def test_subjects_are_drawn_near_their_belief_point(paper):
    points = (BeliefPointConfig((10.0, 10.0), 2.0), BeliefPointConfig((14.0, 3.0), 1.0))
    rng = np.random.default_rng(5)
    draws = np.array([draw_subject_positions(paper, points, rng) for _ in range(4000)])
    std = paper.belief.subject_draw_std_m
    for k, p in enumerate(points[:2]):  # S1 near point 0, S2 near point 1
        np.testing.assert_allclose(draws[:, k].mean(axis=0), p.position_m, atol=4 * std / 60)
        np.testing.assert_allclose(draws[:, k].std(axis=0), std, rtol=0.06)


def test_subjects_drawn_at_the_edge_are_clipped_into_the_map(paper):
    s = dataclasses.replace(paper, subjects=(SubjectConfig("S1", "S1", None, 0),))
    points = [((0.1, 19.9), 1.0)]  # (xy, c) tuples are accepted too
    rng = np.random.default_rng(6)
    draws = np.array([draw_subject_positions(s, points, rng)[0] for _ in range(500)])
    assert np.all((draws >= 0) & (draws <= 20))
    assert np.any(draws[:, 0] == 0.0) and np.any(draws[:, 1] == 20.0)


def test_explicit_subject_positions_and_determinism():
    tiny = load_scenario("tiny")
    w = World(tiny, tiny.belief.points, np.random.default_rng(0))
    assert w.subject_ids == ("S1", "S2")
    np.testing.assert_array_equal(w.subject_positions, [[9.0, 6.6], [7.0, 9.2]])
    paper = load_scenario("paper_default")
    a = World(paper, draw_belief_points(paper, r := np.random.default_rng(9)), r)
    b = World(paper, draw_belief_points(paper, r := np.random.default_rng(9)), r)
    np.testing.assert_array_equal(a.subject_positions, b.subject_positions)


# --- wind --------------------------------------------------------------------------------------


def test_windy_scenario_has_wind_at_s1_only():
    windy = load_scenario("windy")
    w = World(windy, windy.belief.points, np.random.default_rng(0))
    zone = windy.environment.wind_zones[0]
    assert w.wind_at(w.subject_positions[0])
    assert not w.wind_at(w.subject_positions[1])
    edge = np.array(zone.center_m) + [zone.radius_m - 1e-9, 0]
    assert w.wind_at(edge) and not w.wind_at(edge + [2e-9, 0])
    assert not World(
        load_scenario("paper_default"), windy.belief.points, np.random.default_rng(0)
    ).wind_at(zone.center_m)


# --- sensors -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def world(paper):
    return World(paper, draw_belief_points(paper, rng := np.random.default_rng(3)), rng)


@pytest.mark.parametrize("kind", ["biped", "quadrotor"])
@pytest.mark.parametrize("robot_xy", [(10.0, 10.0), (0.5, 19.5), (20.0, 0.0)])
def test_terrain_samples_lie_in_footprint_and_map(world, kind, robot_xy):
    rng = np.random.default_rng(7)
    radius = world.terrain_radius_m(kind)
    sensing = world.sensing
    n = sensing.biped_terrain_samples if kind == "biped" else sensing.quad_terrain_samples
    for _ in range(50):
        xy, z = world.sense_terrain(robot_xy, kind, rng)
        assert xy.shape == (n, 2) and z.shape == (n,)
        assert np.all(np.linalg.norm(xy - robot_xy, axis=1) <= radius + 1e-12)
        assert np.all(world.in_map(xy))


def test_terrain_noise_and_uniform_footprint_statistics(paper):
    sensing = dataclasses.replace(paper.sensing, quad_terrain_samples=40000)
    w = World(
        dataclasses.replace(paper, sensing=sensing), [((10, 10), 1.0)] * 4, np.random.default_rng(0)
    )
    xy, z = w.sense_terrain((10.0, 10.0), "quadrotor", np.random.default_rng(8))
    err = z - w.terrain.elevation(xy)
    assert abs(err.mean()) < 5 * 0.02 / np.sqrt(len(err))
    assert err.std() == pytest.approx(paper.sensing.terrain_noise_std_m, rel=0.03)
    # uniform over the disk: the fraction within half the radius is a quarter
    r = np.linalg.norm(xy - [10.0, 10.0], axis=1) / w.terrain_radius_m("quadrotor")
    assert np.mean(r < 0.5) == pytest.approx(0.25, abs=0.01)
    assert np.mean(xy[:, 0] > 10.0) == pytest.approx(0.5, abs=0.01)


def test_detection_radius_boundaries(world):
    for kind in ("biped", "quadrotor"):
        r = world.detect_radius_m(kind)
        robot = np.array([10.0, 10.0])
        direction = np.array([0.6, 0.8])
        subjects = {
            "in": robot + (r - 1e-9) * direction,
            "out": robot + (r + 1e-9) * direction,
            "at": robot,
        }
        assert world.detect_subjects(robot, kind, subjects) == ["in", "at"]
    assert world.detect_radius_m("biped") == 1.0 and world.detect_radius_m("quadrotor") == 2.0
    s1 = world.subject_positions[0]
    assert "S1" in world.detect_subjects(s1 + [0.5, 0.0], "biped")
    with pytest.raises(ValueError):
        world.detect_subjects(s1, "tank")


def test_no_subject_samples_cover_the_detection_disk(world):
    rng = np.random.default_rng(11)
    robot = np.array([10.0, 10.0])
    free = np.vstack([world.no_subject_samples(robot, "quadrotor", rng) for _ in range(300)])
    assert len(free) == 300 * world.sensing.no_subject_samples
    r = np.linalg.norm(free - robot, axis=1)
    assert np.all(r <= 2.0 + 1e-12)  # the quadrotor's detection radius
    # uniform over the disk: P(r <= 2 / sqrt(2)) = 1/2
    assert abs(np.mean(r <= 2.0 / np.sqrt(2.0)) - 0.5) < 0.05
    corner = world.no_subject_samples((0.0, 0.0), "biped", rng)
    assert np.all(world.in_map(corner)) and len(corner) == world.sensing.no_subject_samples


def test_initial_terrain_data(world):
    xy, z = world.initial_terrain_data(np.random.default_rng(4))
    assert xy.shape == (40, 2) and z.shape == (40,)
    assert np.all(world.in_map(xy))
    assert np.abs(z - world.terrain.elevation(xy)).max() < 0.1


@pytest.mark.parametrize("seed", range(12))
def test_drawn_belief_points_and_subjects_keep_clear_of_every_start(paper, seed):
    rng = np.random.default_rng(seed)
    points = draw_belief_points(paper, rng)
    subjects = draw_subject_positions(paper, points, rng)
    starts = np.array([r.start[:2] for r in paper.robots])
    d_min = paper.belief.min_start_distance_m
    for xy in [p.position_m for p in points] + list(subjects):
        assert np.min(np.linalg.norm(starts - np.asarray(xy), axis=1)) >= d_min


def test_a_subject_that_cannot_be_drawn_clear_of_the_starts_is_a_clear_error(paper):
    s = dataclasses.replace(paper, subjects=(SubjectConfig("S1", "S1", None, 0),))
    with pytest.raises(ValueError, match="could not draw subject S1 8 m from every robot"):
        draw_subject_positions(s, [((1.5, 1.5), 1.0)], np.random.default_rng(0))


# --- the ground truth by map tiles (sar_viz.simulator.hill_tiles) ---------------------------

MANY = MapConfig(size_m=(120.0, 90.0), rescue_xy_m=(110.0, 80.0))
"""A map with enough hills and ridges for the tiles to cull (hills of 0.6-3 m, ridges up to
0.9 of the map's side, one of zero length, explicit ones partly off the map)."""


@pytest.fixture(scope="module")
def many_features():
    cfg = dataclasses.replace(
        FLAT, tilt=(0.01, -0.02), n_random_hills=400, hill_width_m=(0.6, 3.0),
        hill_height_m=(-1.5, 2.5), n_random_ridges=12, seed=11,
        hills=(HillConfig(center_m=(-3.0, 40.0), height_m=2.0, width_m=2.0),),
        ridges=(RidgeConfig(start_m=(5.0, 5.0), end_m=(110.0, 85.0), height_m=0.7, width_m=1.0),
                RidgeConfig(start_m=(60.0, 30.0), end_m=(60.0, 30.0), height_m=0.5,
                            width_m=1.2)))
    return ProceduralTerrain(cfg, MANY)


def _brute_force(terrain, pts):
    """Every hill and ridge at every point, written out again: the elevation and gradient."""
    z = terrain.config.base_m + pts @ np.asarray(terrain.config.tilt)
    g = np.tile(np.asarray(terrain.config.tilt, dtype=float), (len(pts), 1))
    for h in terrain.hills:
        d = pts - np.asarray(h.center_m)
        b = h.height_m * np.exp(-np.sum(d**2, axis=1) / (2 * h.width_m**2))
        z = z + b
        g -= (b / h.width_m**2)[:, None] * d
    for r in terrain.ridges:
        a, ab = np.asarray(r.start_m), np.subtract(r.end_m, r.start_m)
        L2 = float(ab @ ab)
        t = np.clip((pts - a) @ ab / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(pts))
        d = pts - a - t[:, None] * ab
        b = r.height_m * np.exp(-np.sum(d**2, axis=1) / (2 * r.width_m**2))
        z = z + b
        g -= (b / r.width_m**2)[:, None] * d
    return z, g


def test_tiled_ground_truth_matches_every_feature_to_round_off(many_features):
    terrain = many_features
    assert terrain._hill_lists is not None and terrain._ridge_lists is not None
    # the tiles cull: a point sees a fraction of the hills
    assert terrain._hill_lists.lists.shape[1] < 0.5 * len(terrain.hills)
    rng = np.random.default_rng(3)
    pts = np.vstack([rng.uniform(0.0, MANY.size_m, (4000, 2)),
                     [[0.0, 0.0], [120.0, 90.0], [120.0, 0.0], [0.0, 90.0], [64.0, 90.0]],
                     # off the map: every feature, as without tiles
                     [[-0.5, 10.0], [121.0, 45.0], [30.0, -2.0], [200.0, 300.0]]])
    z, g = terrain.elevation_and_gradient(pts)
    z_ref, g_ref = _brute_force(terrain, pts)
    assert np.abs(z).max() > 1.0 and np.abs(g).max() > 0.5  # a rough terrain
    np.testing.assert_allclose(z, z_ref, rtol=0, atol=1e-13)
    np.testing.assert_allclose(g, g_ref, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(terrain.elevation(pts), z)
    # a query too small for the tiles to pay (one point) takes every feature: the same values
    for q in pts[::400]:
        z1, g1 = terrain.elevation_and_gradient(q[None, :])
        np.testing.assert_allclose(z1, z_ref[pts[:, 0] == q[0]][:1], rtol=0, atol=1e-13)
        np.testing.assert_allclose(g1, g_ref[pts[:, 0] == q[0]][:1], rtol=0, atol=1e-13)


def test_every_tile_lists_each_feature_that_reaches_it(many_features):
    """Brute force over each tile: a hill or ridge left out of a tile's list adds less than
    TAIL_BOUND_M / N anywhere on a dense grid of that tile (its edges included)."""
    from sar_viz.simulator.hill_tiles import TAIL_BOUND_M

    terrain = many_features
    grid = terrain._grid
    u = np.linspace(0.0, 1.0, 9)
    for lists, features in ((terrain._hill_lists, terrain.hills),
                            (terrain._ridge_lists, terrain.ridges)):
        bound = TAIL_BOUND_M / len(features)
        kept = 0
        for j in range(grid.ny):
            x_lo, x_hi, y_lo, y_hi = grid.row(j)
            for i in range(grid.nx):
                gx, gy = np.meshgrid(x_lo[i] + u * (x_hi[i] - x_lo[i]), y_lo + u * (y_hi - y_lo))
                pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
                listed = set(lists.lists[j * grid.nx + i].tolist()) - {lists.pad}
                kept += len(listed)
                for f, feat in enumerate(features):
                    if f in listed:
                        continue
                    if isinstance(feat, HillConfig):
                        d2 = np.sum((pts - np.asarray(feat.center_m)) ** 2, axis=1)
                    else:
                        a, ab = np.asarray(feat.start_m), np.subtract(feat.end_m, feat.start_m)
                        L2 = float(ab @ ab)
                        t = np.clip((pts - a) @ ab / L2, 0, 1) if L2 > 0 else np.zeros(len(pts))
                        d2 = np.sum((pts - a - t[:, None] * ab) ** 2, axis=1)
                    worst = abs(feat.height_m) * np.exp(-d2.min() / (2 * feat.width_m**2))
                    assert worst < bound, (j, i, f)
        assert kept < 0.5 * len(features) * grid.nx * grid.ny  # and most are left out


def test_terrain_without_enough_features_is_evaluated_in_full(paper):
    """paper_default's 9 hills all reach every tile of its 20 m map: no lists, every hill at
    every point, as before the tiles."""
    terrain = ProceduralTerrain(paper.terrain, paper.map)
    assert terrain._grid is None
    pts = np.random.default_rng(4).uniform(0.0, 20.0, (500, 2))
    z_ref, g_ref = _brute_force(terrain, pts)
    np.testing.assert_allclose(terrain.elevation(pts), z_ref, rtol=0, atol=1e-13)
    np.testing.assert_allclose(terrain.gradient(pts), g_ref, rtol=0, atol=1e-13)


@pytest.mark.parametrize("name", ["paper_default", "large_area"])
def test_a_teams_sensing_in_one_evaluation_equals_one_call_per_robot(name):
    """Simulator.sense measures every robot's points at once; World.sense_terrain one robot
    at a time: the same rng stream gives the same points and elevations, to the bit."""
    from sar_viz.simulator.simulator import Simulator

    sc = load_scenario(name)
    rng_world = np.random.default_rng(0)
    world = World(sc, draw_belief_points(sc, rng_world), rng_world)
    sim = Simulator(sc, world)
    tasks = {r.id: "search" for r in sc.robots}
    for step in range(3):
        got = sim.sense(step, tasks, set(), np.random.default_rng(step))
        rng = np.random.default_rng(step)
        xs, zs = [], []
        for robot in sim.robots.values():
            sensing = robot.profile.sensing(sc)
            if step % sensing.terrain_every_steps == 0:
                x, z = world.sense_terrain(robot.xy, robot.kind, rng,
                                           sim.footprint_radius_m(robot.id))
                xs.append(x)
                zs.append(z)
            world.no_subject_samples(robot.xy, robot.kind, rng)
        assert len(xs) > 1
        np.testing.assert_array_equal(got.terrain_xy, np.concatenate(xs))
        np.testing.assert_array_equal(got.terrain_z, np.concatenate(zs))
