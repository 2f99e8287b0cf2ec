"""The harbour world (GeoJSON map) and what ships sense in it (LiDAR, GNSS, AIS).

Frames: NED, positions are (north, east) in metres, heading 0 = north and clockwise
positive (east = +pi/2); GeoJSON coordinates are [east, north].
"""

import json
import math

import numpy as np
import pytest

from ilfas_cosim.cosim.sensors import AisTracker, Gnss, Lidar, cpa_tcpa, hull_outlines
from ilfas_cosim.cosim.world import Harbour, load_harbour, points_in_polygon
from ilfas_cosim.errors import ConfigError
from ilfas_cosim.paths import project_root

HARBOUR_MAP = project_root() / "cases" / "harbour.geojson"


def arr(*xs):
    return np.array(xs, dtype=float)


@pytest.fixture(scope="module")
def harbour() -> Harbour:
    return load_harbour(HARBOUR_MAP)


# --------------------------------------------------------------------------- LiDAR: walls


def test_lidar_wall_ahead_reads_its_distance_and_away_reads_max_range():
    lidar = Lidar(rays=32, max_range=300.0)
    wall = np.array([[100.0, -50.0, 100.0, 50.0]])  # east-west wall 100 m north
    r = lidar.scan(arr(0), arr(0), arr(0), wall)
    assert r.shape == (1, 32)
    assert r[0, 0] == pytest.approx(100.0, abs=1e-9)  # bow ray
    assert r[0, 16] == 300.0  # stern ray points away
    assert r[0, 8] == 300.0 and r[0, 24] == 300.0  # beams run parallel to the wall
    # rays a little off the bow still hit the wall, at 100 / cos(angle)
    a = lidar.angles[1]
    assert r[0, 1] == pytest.approx(100.0 / math.cos(a), abs=1e-9)
    assert r[0, 31] == pytest.approx(100.0 / math.cos(a), abs=1e-9)
    assert (r <= 300.0).all()


def test_lidar_rays_follow_the_heading():
    lidar = Lidar(rays=32, max_range=300.0)
    wall = np.array([[-50.0, 100.0, 50.0, 100.0]])  # north-south wall 100 m east
    r = lidar.scan(arr(0), arr(0), arr(math.pi / 2), wall)
    assert r[0, 0] == pytest.approx(100.0, abs=1e-9)
    assert r[0, 16] == 300.0
    # heading north, the same wall is abeam to starboard (ray +90 deg = index rays/4)
    r_north = lidar.scan(arr(0), arr(0), arr(0), wall)
    assert r_north[0, 8] == pytest.approx(100.0, abs=1e-9)
    assert r_north[0, 0] == 300.0


def test_lidar_wall_beyond_max_range_and_no_structures_read_max_range():
    lidar = Lidar(rays=16, max_range=80.0)
    wall = np.array([[100.0, -50.0, 100.0, 50.0]])
    assert (lidar.scan(arr(0), arr(0), arr(0), wall) == 80.0).all()
    assert (lidar.scan(arr(0), arr(0), arr(0), np.zeros((0, 4))) == 80.0).all()


def test_lidar_vectorised_over_ships():
    lidar = Lidar(rays=32, max_range=300.0)
    wall = np.array([[100.0, -500.0, 100.0, 500.0]])
    r = lidar.scan(arr(0, 40, -400), arr(0, 200, 0), arr(0, 0, 0), wall)
    assert r.shape == (3, 32)
    assert r[0, 0] == pytest.approx(100.0, abs=1e-9)
    assert r[1, 0] == pytest.approx(60.0, abs=1e-9)
    assert r[2, 0] == 300.0  # 500 m away: out of range (and culled)


def test_lidar_rejects_bad_settings():
    with pytest.raises(ValueError):
        Lidar(rays=0)
    with pytest.raises(ValueError):
        Lidar(max_range=0.0)


# --------------------------------------------------------------------------- LiDAR: ships


def test_lidar_sees_a_ship_abeam_and_is_seen_back():
    lidar = Lidar(rays=32, max_range=300.0)
    north, east, heading = arr(0, 0), arr(0, 50), arr(0, 0)
    length, beam = arr(20, 20), arr(6, 6)
    hulls = hull_outlines(north, east, heading, length, beam)
    assert hulls.shape == (2, 4, 4)
    r = lidar.scan(north, east, heading, np.zeros((0, 4)), hulls)
    # observer: ray +90 deg (starboard) hits the other ship's port side at 50 - 3
    assert r[0, 32 // 4] == pytest.approx(47.0, abs=1e-9)
    # the other ship: ray +270 deg (port) hits the observer's starboard side at 50 - 3
    assert r[1, 3 * 32 // 4] == pytest.approx(47.0, abs=1e-9)
    # nothing ahead or astern of either ship
    assert r[0, 0] == 300.0 and r[0, 16] == 300.0
    assert r[1, 0] == 300.0 and r[1, 16] == 300.0
    # no ray of the observer points west, so none hits its own hull
    assert r[0, 24] == 300.0


def test_hull_outline_corners_follow_heading():
    hull = hull_outlines(arr(10), arr(20), arr(math.pi / 2), arr(20), arr(6))[0]
    corners = {(round(n, 9), round(e, 9)) for n, e in hull[:, :2]}
    # heading east: bow at east 30, stern at east 10, sides at north 10 -/+ 3
    assert corners == {(7.0, 30.0), (13.0, 30.0), (13.0, 10.0), (7.0, 10.0)}
    # each edge's end is the next edge's start (a closed outline)
    np.testing.assert_allclose(hull[:, 2:], np.roll(hull[:, :2], -1, axis=0))


def test_a_single_ship_does_not_see_its_own_hull():
    lidar = Lidar(rays=32, max_range=300.0)
    north, east, heading = arr(0), arr(0), arr(0.3)
    hulls = hull_outlines(north, east, heading, arr(20), arr(6))
    r = lidar.scan(north, east, heading, np.zeros((0, 4)), hulls)
    assert (r == 300.0).all()


def test_ships_do_not_see_their_own_hull_among_many():
    lidar = Lidar(rays=32, max_range=300.0)
    # three ships far apart (beyond max_range of each other)
    north, east, heading = arr(0, 1000, 2000), arr(0, 0, 0), arr(0, 1, 2)
    hulls = hull_outlines(north, east, heading, arr(20, 20, 20), arr(6, 6, 6))
    r = lidar.scan(north, east, heading, np.zeros((0, 4)), hulls)
    assert (r == 300.0).all()


# --------------------------------------------------------------------------- LiDAR: heights


def test_lidar_does_not_see_a_buoy_lower_than_its_mount(harbour):
    # buoy_0: centre (north 0, east -160), radius 2, height 1.5 m
    ship_n, ship_e, hdg = arr(-20), arr(-160), arr(0)
    high = Lidar(rays=32, max_range=300.0, mount_height=3.0)
    r = high.scan(ship_n, ship_e, hdg, harbour.obstacle_segments(min_height=high.mount_height))
    assert r[0, 0] > 30.0  # the buoy 18 m ahead is under the beam


def test_lidar_mounted_low_sees_the_buoy(harbour):
    ship_n, ship_e, hdg = arr(-20), arr(-160), arr(0)
    low = Lidar(rays=32, max_range=300.0, mount_height=1.0)
    r = low.scan(ship_n, ship_e, hdg, harbour.obstacle_segments(min_height=1.0))
    assert r[0, 0] == pytest.approx(18.0, abs=0.5)  # buoy is an octagon of radius 2


def test_obstacle_segments_filter_by_height(harbour):
    all_segs = harbour.obstacle_segments()
    tall = harbour.obstacle_segments(min_height=3.0)
    assert all_segs.ndim == 2 and all_segs.shape[1] == 4
    n_buoy_edges = sum(len(a.vertices) for a in harbour.of_kind("buoy"))
    n_beach_edges = sum(len(a.vertices) for a in harbour.areas if a.name == "west_beach")
    assert n_buoy_edges == 6 * 8
    # strictly taller than min_height: 1.5 m buoys and the 3 m beach drop out
    assert len(all_segs) - len(tall) == n_buoy_edges + n_beach_edges
    assert harbour.obstacle_segments(min_height=100.0).shape == (0, 4)


# --------------------------------------------------------------------------- harbour map


def test_harbour_on_obstacle(harbour):
    # inside 'city' land (north 1200..2500)
    assert harbour.on_obstacle(arr(1800), arr(0)).tolist() == [True]
    # inside the west breakwater (north 380..400, east -700..-150) and the east one
    assert harbour.on_obstacle(arr(390, 390), arr(-400, 400)).tolist() == [True, True]
    # entrance gap between the breakwaters, and offshore
    assert harbour.on_obstacle(arr(390), arr(0)).tolist() == [False]
    assert harbour.on_obstacle(arr(-1000), arr(0)).tolist() == [False]
    # inside a buoy
    assert harbour.on_obstacle(arr(0.0), arr(-160.0)).tolist() == [True]
    # scalars are accepted
    assert harbour.on_obstacle(-1000.0, 500.0).shape == (1,)


def test_harbour_contents(harbour):
    assert harbour.name == "busan_north_port_like"
    assert harbour.source == HARBOUR_MAP
    assert harbour.bounds == (-2000.0, 2500.0, -2000.0, 2000.0)
    kind, p = harbour.points["offshore_south"]
    assert kind == "destination"
    np.testing.assert_allclose(harbour.point("offshore_south"), [-1800.0, 0.0])
    # GeoJSON [east, north] becomes (north, east)
    np.testing.assert_allclose(harbour.point("berth_1"), [1050.0, -300.0])
    destinations = {n for n, (k, _) in harbour.points.items() if k == "destination"}
    assert {"offshore_south", "offshore_southwest", "offshore_southeast"} <= destinations
    assert "map" not in {a.name for a in harbour.areas}  # bounds is not an area
    lanes = {a.name: a for a in harbour.of_kind("channel_lane")}
    assert set(lanes) == {"inbound_lane", "outbound_lane"}
    assert lanes["inbound_lane"].properties["heading_deg"] == 0.0
    assert {a.name for a in harbour.obstacles} >= {"city", "west_breakwater", "buoy_0"}
    assert all(a.height > 0 for a in harbour.obstacles)
    # berths are not inside structures
    for name in ("berth_1", "berth_2", "berth_3"):
        n, e = harbour.point(name)
        assert not harbour.on_obstacle(arr(n), arr(e))[0], name


def test_unknown_point_names_the_known_ones(harbour):
    with pytest.raises(ConfigError, match="no destination or berth named 'atlantis'.*berth_1"):
        harbour.point("atlantis")


def test_harbour_inside_bounds(harbour):
    inside = harbour.inside_bounds(arr(0, 2500, -2000, 2600, 0, -2001),
                                   arr(0, 2000, -2000, 0, 2100, 0))
    assert inside.tolist() == [True, True, True, False, False, False]


def test_harbour_to_wgs84(harbour):
    fc = harbour.to_wgs84()
    assert fc["type"] == "FeatureCollection"
    json.dumps(fc)  # plain JSON types only
    feats = {f["properties"]["name"]: f for f in fc["features"]}
    assert len(feats) == len(harbour.areas) + len(harbour.points)
    lons, lats = [], []
    for f in fc["features"]:
        g = f["geometry"]
        if g["type"] == "Polygon":
            ring = g["coordinates"][0]
            assert ring[0] == ring[-1]  # closed ring
            pts = ring
        else:
            assert g["type"] == "Point"
            pts = [g["coordinates"]]
        for lon, lat in pts:
            lons.append(lon)
            lats.append(lat)
    assert max(abs(x - 129.045) for x in lons) < 0.05
    assert max(abs(y - 35.089) for y in lats) < 0.05
    # 1800 m south: latitude offset of 1800 m on the Earth's mean radius
    lon, lat = feats["offshore_south"]["geometry"]["coordinates"]
    assert lon == pytest.approx(129.045, abs=1e-7)
    assert lat == pytest.approx(35.089 - math.degrees(1800 / 6371008.8), abs=1e-6)
    # 1200 m east at lat 35.089: one degree of longitude is ~91.1 km there
    lon, lat = feats["offshore_southeast"]["geometry"]["coordinates"]
    metres_per_deg_lon = 111195 * math.cos(math.radians(35.089))
    assert (lon - 129.045) * metres_per_deg_lon == pytest.approx(1200, rel=1e-3)
    assert feats["city"]["properties"]["kind"] == "land"
    assert feats["city"]["properties"]["height"] == 30.0


# --------------------------------------------------------------------------- bad maps


def _write_map(tmp_path, features, bounds=True, name="bad.geojson"):
    feats = list(features)
    if bounds:
        feats.insert(0, _polygon("map", "bounds", [[-100, -100], [100, -100], [100, 100],
                                                   [-100, 100], [-100, -100]]))
    path = tmp_path / name
    path.write_text(json.dumps({"type": "FeatureCollection",
                                "properties": {"origin_lat": 35.0, "origin_lon": 129.0},
                                "features": feats}))
    return path


def _polygon(name, kind, ring, **props):
    return {"type": "Feature", "properties": {"name": name, "kind": kind, **props},
            "geometry": {"type": "Polygon", "coordinates": [ring]}}


SQUARE = [[0, 0], [10, 0], [10, 10], [0, 10], [0, 0]]


def test_a_small_valid_map_loads(tmp_path):
    h = load_harbour(_write_map(tmp_path, [_polygon("rock", "land", SQUARE, height=5.0)]))
    assert [a.name for a in h.areas] == ["rock"]
    assert h.bounds == (-100.0, 100.0, -100.0, 100.0)
    assert h.on_obstacle(arr(5), arr(5)).tolist() == [True]


def test_unclosed_polygon_ring_is_named(tmp_path):
    ring = [[0, 0], [10, 0], [10, 10], [0, 10]]
    path = _write_map(tmp_path, [_polygon("open_pier", "pier", ring, height=4.0)])
    with pytest.raises(ConfigError, match="'open_pier'.*closed"):
        load_harbour(path)


def test_self_intersecting_polygon_is_named(tmp_path):
    # bow-tie with unequal lobes: edges 0 and 2 cross
    ring = [[0, 0], [10, 10], [10, 0], [0, 20], [0, 0]]
    path = _write_map(tmp_path, [_polygon("twisted_quay", "quay", ring, height=4.0)])
    with pytest.raises(ConfigError, match="'twisted_quay'.*self-intersecting"):
        load_harbour(path)


def test_symmetric_bow_tie_is_rejected_and_named(tmp_path):
    # equal lobes cancel in the signed area; whichever check fires, the feature is named
    ring = [[0, 0], [10, 10], [10, 0], [0, 10], [0, 0]]
    path = _write_map(tmp_path, [_polygon("bowtie", "land", ring, height=4.0)])
    with pytest.raises(ConfigError, match="'bowtie'"):
        load_harbour(path)


@pytest.mark.parametrize("height", [None, 0.0, -2.0])
def test_obstacle_without_positive_height_is_named(tmp_path, height):
    props = {} if height is None else {"height": height}
    path = _write_map(tmp_path, [_polygon("flat_buoy", "buoy", SQUARE, **props)])
    with pytest.raises(ConfigError, match="obstacle 'flat_buoy' needs a positive 'height'"):
        load_harbour(path)


def test_non_obstacle_area_needs_no_height(tmp_path):
    h = load_harbour(_write_map(tmp_path, [_polygon("park", "anchorage", SQUARE)]))
    assert h.of_kind("anchorage")[0].height == 0.0
    assert h.obstacles == []
    assert h.obstacle_segments().shape == (0, 4)


def test_non_numeric_height_is_a_config_error(tmp_path):
    path = _write_map(tmp_path, [_polygon("tall_buoy", "buoy", SQUARE, height="tall")])
    with pytest.raises(ConfigError, match="'tall_buoy'"):
        load_harbour(path)


def test_missing_bounds_is_reported(tmp_path):
    path = _write_map(tmp_path, [_polygon("rock", "land", SQUARE, height=5.0)], bounds=False)
    with pytest.raises(ConfigError, match="no feature of kind 'bounds'"):
        load_harbour(path)


def test_invalid_json_is_reported_with_the_file(tmp_path):
    path = tmp_path / "broken.geojson"
    path.write_text('{"type": "FeatureCollection", "features": [\n  {"type": }\n]}')
    with pytest.raises(ConfigError, match=r"broken\.geojson: invalid JSON at line 2"):
        load_harbour(path)


def test_missing_file_is_reported(tmp_path):
    with pytest.raises(ConfigError, match=r"nowhere\.geojson does not exist"):
        load_harbour(tmp_path / "nowhere.geojson")


def test_not_a_feature_collection_is_reported(tmp_path):
    path = tmp_path / "feature.geojson"
    path.write_text(json.dumps({"type": "Feature", "properties": {}, "geometry": None}))
    with pytest.raises(ConfigError, match="must be a GeoJSON FeatureCollection"):
        load_harbour(path)


def test_top_level_json_array_is_a_config_error(tmp_path):
    path = tmp_path / "array.geojson"
    path.write_text("[]")
    with pytest.raises(ConfigError, match="FeatureCollection"):
        load_harbour(path)


def test_feature_without_kind_and_bad_geometry_are_named(tmp_path):
    feat = _polygon("mystery", "land", SQUARE, height=5.0)
    del feat["properties"]["kind"]
    with pytest.raises(ConfigError, match="'mystery' has no 'kind'"):
        load_harbour(_write_map(tmp_path, [feat]))
    line = {"type": "Feature", "properties": {"name": "cable", "kind": "land", "height": 1},
            "geometry": {"type": "LineString", "coordinates": [[0, 0], [1, 1]]}}
    with pytest.raises(ConfigError, match="'cable' has geometry 'LineString'"):
        load_harbour(_write_map(tmp_path, [line]))
    point = {"type": "Feature", "properties": {"name": "nowhere", "kind": "destination"},
             "geometry": {"type": "Point", "coordinates": [1.0]}}
    with pytest.raises(ConfigError, match="point 'nowhere' needs"):
        load_harbour(_write_map(tmp_path, [point]))


# --------------------------------------------------------------------------- polygons


def test_points_in_square():
    square = np.array([[0.0, 0.0], [0.0, 10.0], [10.0, 10.0], [10.0, 0.0]])  # (north, east)
    n = arr(5, 1, 9, -1, 11, 5, 5)
    e = arr(5, 1, 9, 5, 5, -1, 11)
    assert points_in_polygon(n, e, square).tolist() == [True, True, True,
                                                        False, False, False, False]


def test_points_in_concave_l_shape():
    # L: the 10x10 square minus its north-east quarter (north 5..10, east 5..10)
    ell = np.array([[0.0, 0.0], [0.0, 10.0], [5.0, 10.0], [5.0, 5.0], [10.0, 5.0], [10.0, 0.0]])
    n = arr(2, 2, 8, 8, 4, 12, -1)
    e = arr(2, 8, 2, 8, 6, 2, 2)
    assert points_in_polygon(n, e, ell).tolist() == [True, True, True, False, True, False,
                                                     False]
    # vertex order (clockwise or counter-clockwise) does not matter
    assert points_in_polygon(n, e, ell[::-1]).tolist() == points_in_polygon(n, e, ell).tolist()


def test_points_in_polygon_keeps_the_point_array_shape():
    square = np.array([[0.0, 0.0], [0.0, 10.0], [10.0, 10.0], [10.0, 0.0]])
    n, e = np.meshgrid(np.linspace(-5, 15, 21), np.linspace(-5, 15, 21), indexing="ij")
    inside = points_in_polygon(n, e, square)
    assert inside.shape == (21, 21)
    expect = (n > 0) & (n < 10) & (e > 0) & (e < 10)
    interior = (n != 0) & (n != 10) & (e != 0) & (e != 10)  # skip points on the edges
    assert (inside[interior] == expect[interior]).all()


# --------------------------------------------------------------------------- AIS


def test_ais_tracker_follows_a_constant_velocity_ship():
    dt, vn, ve = 1.0, 2.0, 1.0
    tracker = AisTracker(n_ships=1, dt=dt, report_interval=2.0, position_std=5.0)
    assert tracker.every == 2
    tracker.reset(arr(0), arr(0), arr(vn), arr(ve))
    rng = np.random.default_rng(0)
    for k in range(1, 201):
        est = tracker.update(arr(vn * k * dt), arr(ve * k * dt), rng)
    assert est.shape == (1, 4)
    t = 200 * dt
    assert abs(est[0, 2] - vn) < 0.3 and abs(est[0, 3] - ve) < 0.3
    assert math.hypot(est[0, 0] - vn * t, est[0, 1] - ve * t) < 6.0


def test_ais_tracker_learns_velocity_it_was_not_told_and_is_consistent():
    # many independent targets, reset with zero velocity: reports alone reveal the motion
    m, dt = 40, 1.0
    tracker = AisTracker(n_ships=m, dt=dt, report_interval=2.0, position_std=5.0)
    zeros = np.zeros(m)
    n0, e0 = np.linspace(0, 390, m), np.linspace(0, -390, m)
    tracker.reset(n0, e0, zeros, zeros)
    vn, ve = 2.0, -1.5
    rng = np.random.default_rng(1)
    for k in range(1, 301):
        est = tracker.update(n0 + vn * k * dt, e0 + ve * k * dt, rng)
    err_v = est[:, 2:] - [vn, ve]
    err_p = est[:, :2] - np.stack([n0 + vn * 300 * dt, e0 + ve * 300 * dt], -1)
    # unbiased on average over the targets
    assert np.abs(err_v.mean(axis=0)).max() < 0.25
    assert np.abs(err_p.mean(axis=0)).max() < 1.5
    rms_v, rms_p = np.sqrt(np.mean(err_v**2)), np.sqrt(np.mean(err_p**2))
    assert rms_v < 0.4 and rms_p < 4.0  # better than a single 5 m report
    # the filter is never overconfident: its own standard deviations bound the actual
    # errors (it assumes 0.2 m/s^2 manoeuvring noise, so for a steady ship it is cautious)
    sd_v = math.sqrt(tracker.covariance[2, 2])
    sd_p = math.sqrt(tracker.covariance[0, 0])
    assert rms_v < 1.2 * sd_v and rms_p < 1.2 * sd_p


def test_ais_tracker_equals_one_filterpy_filter_per_target():
    # the shared-gain tracker must give what independent filterpy filters give
    from filterpy.kalman import KalmanFilter

    m, dt, std = 5, 1.0, 5.0
    tracker = AisTracker(n_ships=m, dt=dt, report_interval=2.0, position_std=std)
    rng0 = np.random.default_rng(3)
    n0, e0 = rng0.uniform(-500, 500, m), rng0.uniform(-500, 500, m)
    vn, ve = rng0.uniform(-3, 3, m), rng0.uniform(-3, 3, m)
    tracker.reset(n0, e0, vn * 0.5, ve * 0.0)
    filters = []
    for k in range(m):
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.F, kf.H, kf.R, kf.Q = (tracker.kf.F.copy(), tracker.kf.H.copy(),
                                  tracker.kf.R.copy(), tracker.kf.Q.copy())
        kf.x = np.array([n0[k], e0[k], vn[k] * 0.5, 0.0])
        kf.P = AisTracker.initial_covariance(std)
        filters.append(kf)
    rng_a, rng_b = np.random.default_rng(9), np.random.default_rng(9)
    for step in range(1, 41):
        north, east = n0 + vn * step, e0 + ve * step
        est = tracker.update(north, east, rng_a)
        noise = rng_b.normal(0.0, std, (m, 2)) if step % 2 == 0 else None
        for k, kf in enumerate(filters):
            kf.predict()
            if noise is not None:
                kf.update(np.array([north[k] + noise[k, 0], east[k] + noise[k, 1]]))
            np.testing.assert_allclose(est[k], kf.x, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(tracker.covariance, filters[-1].P, rtol=1e-12)


def test_ais_tracker_only_predicts_between_reports():
    tracker = AisTracker(n_ships=1, dt=1.0, report_interval=3.0, position_std=5.0)
    tracker.reset(arr(0), arr(0), arr(1), arr(0))
    rng = np.random.default_rng(0)
    # the ship is reported far away, but the first two updates are pure predictions
    est = tracker.update(arr(1000), arr(1000), rng).copy()
    np.testing.assert_allclose(est[0], [1.0, 0.0, 1.0, 0.0])
    est = tracker.update(arr(1000), arr(1000), rng).copy()
    np.testing.assert_allclose(est[0], [2.0, 0.0, 1.0, 0.0])
    est = tracker.update(arr(1000), arr(1000), rng).copy()
    assert est[0, 0] > 3.0 and est[0, 1] > 0.0  # the report pulls the estimate


def test_ais_tracker_update_without_reset():
    tracker = AisTracker(n_ships=1, dt=1.0, report_interval=2.0, position_std=5.0)
    rng = np.random.default_rng(0)
    est = tracker.update(arr(0), arr(0), rng)
    assert est.shape == (1, 4)


def test_cpa_tcpa_head_on_with_lateral_offset():
    # own ship at origin heading north at 5 m/s, other 1000 m north, 50 m east, heading south
    rel_pos = arr(1000, 50)
    rel_vel = arr(-5 - 5, 0)
    cpa, tcpa = cpa_tcpa(rel_pos, rel_vel)
    assert cpa == pytest.approx(50.0, abs=1e-9)
    assert tcpa == pytest.approx(100.0, abs=1e-9)


def test_cpa_tcpa_opening_and_static():
    # opening: the ships move apart, the closest point is now
    cpa, tcpa = cpa_tcpa(arr(1000, 50), arr(10, 0))
    assert tcpa == 0.0
    assert cpa == pytest.approx(math.hypot(1000, 50))
    # no relative motion: TCPA 0, CPA the current distance
    cpa, tcpa = cpa_tcpa(arr(30, 40), arr(0, 0))
    assert tcpa == 0.0 and cpa == pytest.approx(50.0)


def test_cpa_tcpa_vectorised():
    rel_pos = np.array([[1000.0, 50.0], [1000.0, 50.0], [0.0, 100.0]])
    rel_vel = np.array([[-10.0, 0.0], [10.0, 0.0], [0.0, -4.0]])
    cpa, tcpa = cpa_tcpa(rel_pos, rel_vel)
    assert cpa.shape == tcpa.shape == (3,)
    np.testing.assert_allclose(cpa, [50.0, math.hypot(1000, 50), 0.0], atol=1e-9)
    np.testing.assert_allclose(tcpa, [100.0, 0.0, 25.0], atol=1e-9)


# --------------------------------------------------------------------------- GNSS


def test_gnss_without_noise_returns_inputs_unchanged():
    gnss = Gnss()
    north, east, heading = arr(1, 2), arr(3, 4), arr(0.1, 0.2)
    rng = np.random.default_rng(0)
    n, e, h = gnss.measure(north, east, heading, rng)
    np.testing.assert_array_equal(n, north)
    np.testing.assert_array_equal(e, east)
    np.testing.assert_array_equal(h, heading)
    # and draws nothing from the generator
    assert rng.random() == np.random.default_rng(0).random()


def test_gnss_noise_has_the_configured_std():
    gnss = Gnss(position_std=2.0, heading_std=0.05)
    m = 20000
    north, east, heading = np.full(m, 100.0), np.full(m, -50.0), np.full(m, 1.0)
    n, e, h = gnss.measure(north, east, heading, np.random.default_rng(0))
    assert n.shape == e.shape == h.shape == (m,)
    assert np.std(n - north) == pytest.approx(2.0, rel=0.03)
    assert np.std(e - east) == pytest.approx(2.0, rel=0.03)
    assert np.std(h - heading) == pytest.approx(0.05, rel=0.03)
    assert abs(np.mean(n - north)) < 0.1 and abs(np.mean(e - east)) < 0.1
    # north and east noise are independent draws
    assert abs(np.corrcoef(n - north, e - east)[0, 1]) < 0.05
    # inputs are not modified in place
    assert (north == 100.0).all() and (heading == 1.0).all()


# --------------------------------------------------------------------------- C kernels


def test_lidar_kernel_equals_the_numpy_reference_on_random_scenes():
    rng = np.random.default_rng(11)
    lidar = Lidar(rays=48, max_range=250.0)
    hits = 0
    for _ in range(20):
        n = int(rng.integers(1, 10))
        north, east = rng.uniform(-400, 400, n), rng.uniform(-400, 400, n)
        heading = rng.uniform(-4, 4, n)
        a = rng.uniform(-500, 500, (int(rng.integers(0, 40)), 2))
        walls = np.hstack([a, a + rng.normal(0, 80, a.shape)])
        hulls = hull_outlines(north, east, heading, rng.uniform(10, 60, n), rng.uniform(3, 10, n))
        fast = lidar.scan(north, east, heading, walls, hulls)
        ref = lidar.scan_reference(north, east, heading, walls, hulls)
        np.testing.assert_allclose(fast, ref, rtol=1e-9, atol=1e-9)
        hits += int((ref < 250.0).sum())
    assert hits > 100  # the scenes really exercise hits, not only empty rays


def test_locate_kernel_equals_the_numpy_reference(harbour):
    rng = np.random.default_rng(5)
    n0, n1, e0, e1 = harbour.bounds
    north, east = rng.uniform(n0, n1, (40, 5)), rng.uniform(e0, e1, (40, 5))
    fast = harbour.locate(north, east)
    assert fast.shape == (40, 5, len(harbour.areas)) and fast.dtype == bool
    np.testing.assert_array_equal(fast, harbour.locate_reference(north, east))
    assert fast.any() and not fast.all()
    # and both agree with the single-polygon even-odd test
    for k, area in enumerate(harbour.areas):
        np.testing.assert_array_equal(fast[..., k], area.contains(north, east))


def test_ais_tracker_replays_its_steady_state_gain_over_long_episodes():
    from filterpy.kalman import KalmanFilter

    std = 5.0
    tracker = AisTracker(n_ships=1, dt=1.0, report_interval=2.0, position_std=std)
    tracker.reset(arr(0), arr(0), arr(1), arr(0))
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.F, kf.H, kf.R, kf.Q = tracker.kf.F, tracker.kf.H, tracker.kf.R, tracker.kf.Q
    kf.x, kf.P = np.array([0.0, 0.0, 1.0, 0.0]), AisTracker.initial_covariance(std)
    rng_a, rng_b = np.random.default_rng(4), np.random.default_rng(4)
    for step in range(1, 3001):
        est = tracker.update(arr(step * 1.0), arr(0.0), rng_a)
        kf.predict()
        if step % 2 == 0:
            kf.update(np.array([step * 1.0, 0.0]) + rng_b.normal(0.0, std, 2))
    assert tracker._steady is not None and len(tracker._gains) < 1000  # bounded memory
    np.testing.assert_allclose(est[0], kf.x, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(tracker.covariance, kf.P, rtol=1e-9)


def test_decision_geometry_kernel_equals_numpy(harbour):
    from ilfas_cosim.cosim.geometry import DecisionGeometry

    rng = np.random.default_rng(2)
    n = 6
    states = np.zeros((n, 8))
    states[:, 0], states[:, 1] = rng.uniform(-1500, 300, n), rng.uniform(-1500, 1500, n)
    states[:, 2], states[:, 3], states[:, 4] = rng.uniform(0, 6.3, n), rng.uniform(0, 5, n), \
        rng.normal(0, 0.3, n)
    length, beam = rng.uniform(10, 70, n), rng.uniform(3, 12, n)
    g = DecisionGeometry(states, length, beam, *harbour.area_index(), np.zeros(8), 300.0,
                         harbour.obstacle_segments(3.0), 3)
    g.update(0.3, -0.2)
    c, s = np.cos(states[:, 2]), np.sin(states[:, 2])
    np.testing.assert_allclose(g.velocity[:, 0], states[:, 3] * c - states[:, 4] * s + 0.3)
    np.testing.assert_allclose(g.velocity[:, 1], states[:, 3] * s + states[:, 4] * c - 0.2)
    outlines = hull_outlines(states[:, 0], states[:, 1], states[:, 2], length, beam)
    np.testing.assert_allclose(g.outlines, outlines, atol=1e-9)
    np.testing.assert_allclose(g.points[:, 0], states[:, :2])
    np.testing.assert_array_equal(g.inside, harbour.locate_reference(g.points[..., 0],
                                                                     g.points[..., 1]))
