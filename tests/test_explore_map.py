"""Tests of the spatial exploration (nodes/explore/): the occupancy grid against walls cast analytically,
the configuration map, the map file and resuming, the point clouds, the figure, and ``explore.map`` in graphs."""
from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, strategies as st
from hypothesis.extra import numpy as hnp

from flowgraph_nodes.explore import map_node
from flowgraph_nodes.explore.cloud import read_ply_vertices
from flowgraph_nodes.explore.configmap import BLOCKED, REACHABLE, UNEXPLORED, ConfigurationMap, state_label
from flowgraph_nodes.explore.occupancy import OccupancyGrid
from flowgraph_nodes.explore.series import TimeSeries
from flowgraph_nodes.explore.store import MapState, load_map, save_map

VOXEL = 0.01


def png_size(path) -> tuple[int, int]:
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def voxels_along(grid: OccupancyGrid, origin, direction, length, step=2e-4) -> list[int]:
    """The voxels a ray passes through in (0, length), in order, sampled finely (the reference for the traversal)."""
    t = np.arange(step, length, step)
    flat = grid.index_of(np.asarray(origin) + t[:, None] * np.asarray(direction))
    out: list[int] = []
    for f in flat:
        if f >= 0 and (not out or out[-1] != f):
            out.append(int(f))
    return out


def wall_rays(axis: int, wall: float, n: int, seed: int = 0):
    """Rays from several origins toward the plane coordinate[axis] = wall, with the distances cast analytically."""
    rng = np.random.default_rng(seed)
    origins = rng.uniform(-0.1, 0.1, (n, 3))
    origins[:, axis] = rng.uniform(0.0, 0.1, n)
    directions = rng.uniform(-0.7, 0.7, (n, 3))
    directions[:, axis] = 1.0                                     # toward the wall, at up to 45 deg
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    distances = (wall - origins[:, axis]) / directions[:, axis]
    return origins, directions, distances


# --------------------------------------------------------------------------
# the occupancy grid
# --------------------------------------------------------------------------

@pytest.mark.parametrize("axis, wall", [(0, 0.30), (2, 0.4537)])      # on a voxel boundary, and between two
def test_a_wall_is_occupied_on_its_plane_and_free_before_it(axis, wall):
    grid = OccupancyGrid([-0.45, -0.45, -0.45], [0.55, 0.45, 0.6], VOXEL)
    origins, directions, distances = wall_rays(axis, wall, 60)
    assert distances.max() < 0.8
    hits = grid.integrate(origins, directions, distances, max_range=0.8)
    assert (hits >= 0).all()
    states = grid.states().reshape(-1)
    centres = grid.occupied()
    assert len(centres) >= 40 and grid.occupied_count == len(centres)
    # every occupied voxel lies on the wall's plane, to within one voxel
    assert np.abs(centres[:, axis] - wall).max() <= VOXEL
    # the voxel each ray marked is the one it is in as it reaches the wall
    ends = origins + (distances - 1e-9)[:, None] * directions
    np.testing.assert_array_equal(hits, grid.index_of(ends))
    for o, d, r in zip(origins, directions, distances):
        before = voxels_along(grid, o, d, r)
        assert before[-1] in hits
        # free along the ray, except the wall's layer where another ray's hit may have landed
        c = grid.centres(before)
        clear = np.array(before)[c[:, axis] < wall - VOXEL]
        assert (states[clear] == -1).all() and len(clear) > 10
    # nothing behind the wall was touched
    everything = grid.centres(np.arange(states.size))
    assert (states[everything[:, axis] > wall + VOXEL] == 0).all()
    assert grid.free_count == int((states == -1).sum())


def test_traversal_visits_the_voxels_the_ray_passes_through():
    """Against fine sampling: rays from inside and outside the grid, through edges and corners, hits and misses."""
    rng = np.random.default_rng(7)
    for trial in range(60):
        grid = OccupancyGrid([-0.2, -0.2, 0.0], [0.2, 0.2, 0.3], 0.02)
        o = rng.uniform([-0.3, -0.3, -0.1], [0.3, 0.3, 0.4])
        if trial % 3 == 0:
            o = np.round(o / 0.02) * 0.02                            # on voxel corners
        d = rng.normal(size=3)
        if trial % 4 == 0:
            d[trial % 3] = 0.0                                        # parallel to a plane
        d /= np.linalg.norm(d)
        r = rng.uniform(0.05, 0.6) if trial % 5 else 0.0
        grid.integrate(o, d, r, max_range=0.5)
        length = r if 0 < r <= 0.5 else 0.5
        seen = voxels_along(grid, o, d, length, step=1e-5)
        occupied = set(np.flatnonzero(grid.states().reshape(-1) > 0))
        free = set(np.flatnonzero(grid.states().reshape(-1) < 0))
        hit_inside = 0 < r <= 0.5 and grid.index_of(o + r * d)[0] >= 0
        expected_occupied = {seen[-1]} if hit_inside and seen else set()
        assert occupied == expected_occupied, trial
        assert free == set(seen) - expected_occupied, trial


@pytest.mark.parametrize("distance", [0.0, math.nan, math.inf, 0.95])
def test_a_miss_frees_out_to_max_range_and_marks_nothing_occupied(distance):
    grid = OccupancyGrid([-0.05, -0.05, 0.0], [0.05, 0.05, 1.0], VOXEL)
    hits = grid.integrate([0.002, 0.003, 0.1], [0, 0, 1], distance, max_range=0.3)
    assert hits.tolist() == [-1]
    column = grid.states()[5, 5, :]
    z = grid.lower[2] + (np.arange(grid.shape[2]) + 0.5) * VOXEL
    assert (column[(z > 0.1) & (z < 0.4)] == -1).all()
    assert (column[(z < 0.1) | (z > 0.4)] == 0).all()
    assert grid.occupied_count == 0 and grid.free_count == 30 and (grid.states() >= 0).sum() == grid.logodds.size - 30


@pytest.mark.parametrize("distance", [0.05, -0.2])
def test_a_reading_below_min_range_or_negative_changes_nothing(distance):
    grid = OccupancyGrid([-0.05, -0.05, 0.0], [0.05, 0.05, 1.0], VOXEL)
    assert grid.integrate([0, 0, 0.1], [0, 0, 1], distance, max_range=0.8, min_range=0.1).tolist() == [-1]
    assert not grid.logodds.any() and grid.version == 0


def test_log_odds_are_clamped_and_can_change_their_mind():
    grid = OccupancyGrid([-0.05, -0.05, 0.0], [0.05, 0.05, 1.0], VOXEL, clamp=(-1.0, 2.0))
    for _ in range(10):
        hit = grid.integrate([0.001, 0.001, 0.1], [0, 0, 1], 0.3, max_range=0.8)[0]
    values = grid.logodds.reshape(-1)
    assert values[hit] == np.float32(2.0)
    free = np.flatnonzero(values < 0)
    assert len(free) == 29 and (values[free] == np.float32(-1.0)).all()     # z 0.10 .. 0.39; the hit is 0.39 .. 0.40
    # the same ray now sees nothing: the wall voxel is freed step by step, never past the clamp
    for k in range(1, 9):
        grid.integrate([0.001, 0.001, 0.1], [0, 0, 1], 0.0, max_range=0.8)
        assert values[hit] == pytest.approx(max(2.0 - 0.4 * k, -1.0), abs=1e-6)
    assert values[hit] == np.float32(-1.0)
    assert values.min() >= -1.0 and values.max() <= 2.0
    assert grid.probability().reshape(-1)[hit] == pytest.approx(1 / (1 + math.e), abs=1e-6)


def test_a_batch_updates_a_voxel_once_per_ray_and_sums_the_rays():
    grid = OccupancyGrid([-0.05, -0.05, 0.0], [0.05, 0.05, 1.0], VOXEL)
    # three rays into the same voxel column: two hits at the same voxel, one passing it
    grid.integrate([[0.001, 0.001, 0.1]] * 3, [0, 0, 1], [0.3, 0.3, 0.5], max_range=0.8)
    values = grid.logodds.reshape(-1)
    hit = grid.index_of([0.001, 0.001, 0.3999])[0]
    assert values[hit] == pytest.approx(2 * 0.85 - 0.4)
    below = grid.index_of([0.001, 0.001, 0.2])[0]
    assert values[below] == pytest.approx(3 * -0.4)


def test_grid_arrays_round_trip(tmp_path):
    grid = OccupancyGrid([-0.45, -0.45, -0.45], [0.55, 0.45, 0.6], VOXEL)
    grid.integrate(*wall_rays(0, 0.3, 20), max_range=0.8)
    grid.to_npz(tmp_path / "g.npz")
    again = OccupancyGrid.from_npz(tmp_path / "g.npz")
    np.testing.assert_array_equal(again.logodds, grid.logodds)
    assert again.shape == grid.shape and again.same_geometry(grid)
    assert (again.occupied_count, again.free_count) == (grid.occupied_count, grid.free_count)
    np.testing.assert_array_equal(again.occupied(), grid.occupied())


@pytest.mark.parametrize("kwargs, message", [
    ({"voxel": 0.0}, "voxel: expected a positive size"),
    ({"upper": [0.5, 0.5, -0.1]}, "bounds: the upper corner"),
    ({"voxel": 1e-4}, "voxels (at most"),
    ({"clamp": (1.0, 2.0)}, "clamp: expected finite l_min < 0 < l_max"),
    ({"l_free": 0.4}, "l_free: expected log-odds < 0"),
])
def test_grid_params_are_checked(kwargs, message):
    args = {"lower": [0, 0, 0], "upper": [0.5, 0.5, 0.5], "voxel": 0.01, **kwargs}
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        OccupancyGrid(args.pop("lower"), args.pop("upper"), args.pop("voxel"), **args)


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)


@given(n=st.integers(0, 6), data=st.data())
def test_integrate_never_raises_and_keeps_log_odds_within_the_clamp(n, data):
    grid = OccupancyGrid([-0.1, -0.1, 0.0], [0.1, 0.1, 0.2], 0.02, clamp=(-1.5, 2.5))
    for _ in range(2):
        origins = data.draw(hnp.arrays(float, (n, 3), elements=finite_or_not | st.floats(-0.3, 0.3)))
        directions = data.draw(hnp.arrays(float, (n, 3), elements=finite_or_not | st.floats(-1, 1)))
        distances = data.draw(hnp.arrays(float, (n,), elements=finite_or_not | st.floats(0, 1)))
        hits = grid.integrate(origins, directions, distances, max_range=0.5, min_range=0.01)
        assert hits.shape == (n,) and ((hits >= -1) & (hits < grid.logodds.size)).all()
    values = grid.logodds
    assert np.isfinite(values).all() and values.min() >= -1.5 and values.max() <= 2.5
    assert grid.occupied_count == int((values > 0).sum()) and grid.free_count == int((values < 0).sum())
    np.testing.assert_array_equal(grid.occupied_index(), np.flatnonzero(values.reshape(-1) > 0))


# --------------------------------------------------------------------------
# the configuration map
# --------------------------------------------------------------------------

def test_blocked_bins_are_exactly_those_with_contact_per_stiffness_state():
    m = ConfigurationMap(yaw_range=(-40, 40), pitch_range=(-30, 30), bin=10)
    assert m.shape == (8, 6)
    rng = np.random.default_rng(3)
    yaw = rng.uniform(-40, 40, 400)
    pitch = rng.uniform(-30, 30, 400)
    yaw, pitch = yaw[np.abs(yaw) < 30], pitch[np.abs(yaw) < 30]       # the outer yaw bins stay unexplored
    contact = (yaw > 10) & (pitch > 0)                                 # "a box" at positive yaw and pitch
    contact[::7] = True                                                # and a few scattered contacts
    assert m.add("high", yaw, pitch, contact) == len(yaw)
    assert m.add(0.35, [5.0], [5.0], [True]) == 1                      # a pretension as a state: its own map
    states = m.states("high")
    i, j, _ = m.bin_of(yaw, pitch)
    touched = np.zeros(m.shape, bool)
    touched[i, j] = True
    with_contact = np.zeros(m.shape, bool)
    with_contact[i[contact], j[contact]] = True
    assert ((states == BLOCKED) == with_contact).all()
    assert ((states == REACHABLE) == (touched & ~with_contact)).all()
    assert ((states == UNEXPLORED) == ~touched).all()
    assert (states[0] == UNEXPLORED).all() and (states[-1] == UNEXPLORED).all()
    low = m.states("0.35")
    assert low[m.bin_of(5, 5)[0][0], m.bin_of(5, 5)[1][0]] == BLOCKED and (low == BLOCKED).sum() == 1
    assert (low != BLOCKED).sum() == (low == UNEXPLORED).sum()
    assert m.labels == ["high", "0.35"]
    assert (m.states("never") == UNEXPLORED).all()


def test_mixed_bins_by_blocked_fraction_and_range_edges():
    strict = ConfigurationMap((-10, 10), (-10, 10), 10)
    majority = ConfigurationMap((-10, 10), (-10, 10), 10, blocked_fraction=0.5)
    for m in (strict, majority):
        assert m.add("s", [5, 5, 5, -5, -5, -5, 10, -10, 11, math.nan], [5, 5, 5, 5, 5, 5, 10, -10, 0, 0],
                     [True, False, False, True, True, False, False, False, True, True]) == 8
    # bin (1, 1): 1 contact in 4 visits (10, 10 is in it: the upper end is the last bin's); bin (0, 1): 2 in 3
    assert strict.states("s").tolist() == [[REACHABLE, BLOCKED], [UNEXPLORED, BLOCKED]]
    assert majority.states("s").tolist() == [[REACHABLE, BLOCKED], [UNEXPLORED, REACHABLE]]


def test_state_labels():
    assert state_label("high") == "high" and state_label(np.float64(12.5)) == "12.5" and state_label(3) == "3"
    for bad in ("", True, math.nan, None, [1]):
        with pytest.raises(ValueError):
            state_label(bad)


def test_configuration_map_round_trip(tmp_path):
    m = ConfigurationMap((-20, 20), (-20, 30), (10, 5), blocked_fraction=0.25)
    m.add("high", [0, 15], [0, 25], [False, True])
    m.add("low", [-15], [-15], [False])
    m.to_npz(tmp_path / "c.npz")
    again = ConfigurationMap.from_npz(tmp_path / "c.npz")
    assert again.same_grid(m) and again.labels == ["high", "low"] and again.blocked_fraction == 0.25
    for label in m.labels:
        np.testing.assert_array_equal(again.counts[label], m.counts[label])


# --------------------------------------------------------------------------
# the map file
# --------------------------------------------------------------------------

def small_state(voxel=0.02, **grid_kw):
    return MapState(OccupancyGrid([-0.2, -0.2, 0], [0.2, 0.2, 0.6], voxel, **grid_kw),
                    ConfigurationMap((-40, 40), (-40, 40), 10), TimeSeries())


def test_the_map_file_holds_everything(tmp_path):
    st_ = small_state()
    st_.temperature = np.full(st_.grid.shape, np.nan, np.float32)
    st_.grid.integrate([0, 0, 0.1], [0, 0, 1], 0.35, max_range=0.8)
    st_.temperature.reshape(-1)[5] = 31.5
    st_.configurations.add("low", 12, -3, True)
    st_.series.append(0.5, [0, 0, 0.1], [0, 0, 1], 0.35, 31.5, "low", 12, -3, True, True)
    st_.clock, st_.ticks = 0.5, 1
    path = save_map(str(tmp_path / "m.npz"), st_)
    again = load_map(path, small_state().grid, small_state().configurations, temperature=True)
    np.testing.assert_array_equal(again.grid.logodds, st_.grid.logodds)
    np.testing.assert_array_equal(again.configurations.counts["low"], st_.configurations.counts["low"])
    np.testing.assert_array_equal(again.series.values(), st_.series.values())
    assert again.series.states().tolist() == ["low"] and again.series.used == 1
    assert again.temperature.reshape(-1)[5] == np.float32(31.5) and np.isnan(again.temperature).sum() == again.temperature.size - 1
    assert (again.clock, again.ticks) == (0.5, 1)
    assert [p.name for p in tmp_path.iterdir()] == ["m.npz"]           # no temporary file left


def test_a_bad_map_file_is_an_error_naming_the_file(tmp_path):
    text = tmp_path / "text.npz"
    text.write_text("not a map")
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    coarse = tmp_path / "coarse.npz"
    save_map(str(coarse), small_state(voxel=0.04))
    for path, message in [(text, "is not an explore.map file (it cannot be read as .npz: not an .npz archive)"),
                          (other, "is not an explore.map file (no kind marker"),
                          (coarse, "holds a map of voxel 0.04 m over bounds [[-0.2, -0.2, 0], [0.2, 0.2, 0.6]], "
                                   "not voxel 0.02 m")]:
        with pytest.raises(ValueError) as info:
            load_map(str(path), small_state().grid, small_state().configurations)
        assert str(info.value).startswith(str(path)) and message in str(info.value)
    with pytest.raises(ValueError, match="holds configurations over yaw"):
        load_map(str(coarse), small_state(voxel=0.04).grid, ConfigurationMap((-40, 40), (-40, 40), 5))


# --------------------------------------------------------------------------
# the node
# --------------------------------------------------------------------------

def map_graph(path, extra: str = "", voxel: float = 0.02) -> str:
    return f"""
        nodes:
          m:
            type: explore.map
            params: {{path: {str(path)!r}, bounds: [[-0.3, -0.3, 0.0], [0.3, 0.3, 0.6]], voxel: {voxel},
                     yaw_range: [-40, 40], pitch_range: [-40, 40], bin: 10,
                     origin: [0.0, 0.0, 0.15], direction: [0.0, 0.0, 1.0], distance: 0.3{extra}}}
        """


def readings(n: int, seed: int = 5):
    """n ticks of a scan under a plate at z = 0.45, with contact at positive yaw, in two stiffness states."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        yaw, pitch = rng.uniform(-35, 35, 2)
        a, b = math.radians(yaw), math.radians(pitch)
        d = np.array([math.sin(a), math.sin(b), math.cos(a) * math.cos(b)])
        d /= np.linalg.norm(d)
        o = np.array([0.0, 0.0, 0.15]) + 0.05 * d
        distance = (0.45 - o[2]) / d[2]
        out.append({"origin": o.tolist(), "direction": d.tolist(), "distance": float(distance if distance < 0.5 else 0.0),
                    "temperature": 24.0 + k % 3, "stiffness": "high" if k % 2 else "low",
                    "yaw": float(yaw), "pitch": float(pitch), "contact": bool(yaw > 20)})
    return out


def drive(g, rows):
    for row in rows:
        for port, value in row.items():
            g.set(f"m.{port}", value)
        g.tick(0.02)
        assert g.status("m").state == "ok", g.status("m").message


@pytest.fixture
def products(monkeypatch):
    """write_products recorded instead of drawn (the figure takes a second or two): (settings, job) per save."""
    calls = []
    monkeypatch.setattr(map_node, "write_products", lambda settings, job: calls.append((settings, job)) or [])
    return calls


def test_node_accumulates_the_series_and_the_maps(load, products):
    g = load(map_graph(""))
    rows = readings(30)
    drive(g, rows)
    assert g.get("m.rows") == 30
    occupied = g.get("m.occupied")
    assert len(occupied) == g.get("m.occupied_count") > 5
    assert np.abs(occupied[:, 2] - 0.45).max() <= 0.02                  # the plate, within a voxel
    view = g.get("m.occupancy")
    occ = np.asarray(view)
    assert occ.shape == view.shape == (30, 30, 30) and occ.dtype == np.float32 and not occ.flags.writeable
    assert view.voxel == 0.02 and view.lower == (-0.3, -0.3, 0.0)
    np.testing.assert_array_equal(view.occupied(), occupied)
    assert len(view.flowgraph_preview()["points"]) == len(occupied)
    assert g.get("m.free_count") == int((occ < 0).sum())
    maps = g.get("m.configurations")
    assert sorted(maps) == ["high", "low"] and maps["high"].shape == (8, 8)
    for label in ("high", "low"):
        mine = [r for r in rows if r["stiffness"] == label]
        blocked = {(int((r["yaw"] + 40) // 10), int((r["pitch"] + 40) // 10)) for r in mine if r["contact"]}
        assert set(zip(*np.nonzero(maps[label] == BLOCKED))) == blocked
    assert g.get("m.summary").startswith("30 rows (30 used); ")
    assert g.get("m.files") == [] and products == []                   # no path: no files


def test_a_stale_or_missing_reading_updates_only_the_series(load, products):
    g = load(map_graph(""))
    drive(g, readings(4))
    before = g.get("m.occupancy"), g.get("m.configurations")
    for change in ({"stale": True}, {"stale": False, "distance": math.nan}, {"distance": 0.3, "origin": [math.nan] * 3}):
        drive(g, [change])
    assert g.get("m.occupancy") is before[0] and g.get("m.configurations") is before[1]
    assert g.get("m.rows") == 7 and g.get("m.summary").startswith("7 rows (4 used)")
    g.set("m.record", False)
    g.tick(0.02)
    assert g.get("m.rows") == 7


@pytest.mark.parametrize("port, value, message", [
    ("origin", [0.0, 0.1], "input 'origin': expected 3 numbers (x, y, z), got shape (2,)"),
    ("direction", [0.0, 0.0, 2.0], "input 'direction': expected a unit vector, got [0.0, 0.0, 2.0] of length 2"),
    ("distance", -0.1, "input 'distance': expected a distance >= 0 m"),
    ("stiffness", "", "input 'stiffness': expected a stiffness state label"),
])
def test_node_input_errors_name_the_port(load, port, value, message):
    g = load(map_graph(""))
    g.set(f"m.{port}", value)
    g.tick(0.02)
    st_ = g.status("m")
    assert st_.state == "error" and message in st_.message


@pytest.mark.parametrize("extra, message", [
    (", max_range: -1.0", "param 'max_range': expected a positive distance"),
    (", clamp: [0.5, 2.0]", "param 'clamp': expected finite l_min < 0 < l_max"),
    (", blocked_fraction: 1.5", "param 'blocked_fraction': expected 0 <= fraction < 1"),
    (", min_range: 0.9", "param 'min_range': expected 0 <= min_range < max_range = 0.8"),
])
def test_node_param_errors_name_the_param(load, extra, message):
    g = load(map_graph("", extra))
    g.tick(0.02)
    assert g.status("m").state == "error" and message in g.status("m").message
    g = load(map_graph("", voxel=-0.01))
    g.tick(0.02)
    assert "param 'voxel': expected a positive size in metres, got -0.01" in g.status("m").message


def test_save_and_resume_equals_an_uninterrupted_run(load, tmp_path, products):
    rows = readings(40)
    g = load(map_graph(tmp_path / "whole" / "map", ", temperature_grid: true"))
    drive(g, rows)
    g.close()
    g = load(map_graph(tmp_path / "part" / "map", ", temperature_grid: true, save_every: 7"))
    drive(g, rows[:20])
    g.close()
    assert len(products) == 1 + 3                                      # whole: at close; part: at ticks 7, 14 and close
    g = load(map_graph(tmp_path / "part" / "map", ", temperature_grid: true, resume: true"))
    drive(g, rows[20:21])
    assert g.status("m").warnings == []
    drive(g, rows[21:])
    assert g.get("m.rows") == 40
    g.close()
    grid, cfg = OccupancyGrid([-0.3, -0.3, 0.0], [0.3, 0.3, 0.6], 0.02), ConfigurationMap((-40, 40), (-40, 40), 10)
    whole = load_map(str(tmp_path / "whole" / "map.npz"), grid, cfg, temperature=True)
    part = load_map(str(tmp_path / "part" / "map.npz"), grid, cfg, temperature=True)
    np.testing.assert_array_equal(part.grid.logodds, whole.grid.logodds)
    np.testing.assert_array_equal(part.temperature, whole.temperature)
    assert part.configurations.labels == whole.configurations.labels
    for label in whole.configurations.labels:
        np.testing.assert_array_equal(part.configurations.counts[label], whole.configurations.counts[label])
    np.testing.assert_array_equal(part.series.values(), whole.series.values())     # times included
    assert (part.clock, part.ticks) == (whole.clock, whole.ticks) and whole.ticks == 40
    assert whole.grid.occupied_count > 5 and np.isfinite(whole.temperature).sum() > 5


def test_resume_from_a_bad_file_is_an_error_naming_the_file(load, tmp_path, products):
    (tmp_path / "map.npz").write_text("hello")
    g = load(map_graph(tmp_path / "map", ", resume: true"))
    g.tick(0.02)
    st_ = g.status("m")
    assert st_.state == "error"
    assert f"param 'resume': {tmp_path / 'map.npz'} is not an explore.map file" in st_.message
    g = load(map_graph(tmp_path / "coarse", voxel=0.04))
    drive(g, readings(3))
    g.close()
    g = load(map_graph(tmp_path / "coarse", ", resume: true"))
    g.tick(0.02)
    assert f"param 'resume': {tmp_path / 'coarse.npz'} holds a map of voxel 0.04 m" in g.status("m").message


def test_without_resume_an_existing_map_is_replaced_with_a_warning(load, tmp_path, products):
    g = load(map_graph(tmp_path / "map"))
    drive(g, readings(3))
    g.close()
    g = load(map_graph(tmp_path / "map"))
    drive(g, readings(1))
    assert g.status("m").warnings == [f"{tmp_path / 'map.npz'} exists and is replaced at the first save (resume: false)"]
    g.close()
    grid, cfg = OccupancyGrid([-0.3, -0.3, 0.0], [0.3, 0.3, 0.6], 0.02), ConfigurationMap((-40, 40), (-40, 40), 10)
    assert len(load_map(str(tmp_path / "map.npz"), grid, cfg).series) == 1


def test_ply_and_glb_load_back_with_one_point_per_occupied_voxel(tmp_path, monkeypatch):
    import trimesh

    from flowgraph_nodes.explore import cloud, figure
    monkeypatch.setattr(figure, "exploration_figure", lambda *a, **k: _tiny_figure())
    grid = OccupancyGrid([-0.3, -0.3, 0.0], [0.3, 0.3, 0.6], 0.02)
    for r in readings(40):
        grid.integrate(r["origin"], r["direction"], r["distance"], max_range=0.8)
    index = grid.occupied_index()
    k = len(index)
    centres = grid.centres(index)
    prob = grid.probability().reshape(-1)[index]
    job = (centres, prob, np.full(k, 25.0), ConfigurationMap(), centres[:3], 40)
    settings = (str(tmp_path / "scan"), ["png"], "", 0.02, [[-0.3, -0.3, 0.0], [0.3, 0.3, 0.6]], 0.06)
    files = map_node.write_products(settings, job)
    assert [Path(f).name for f in files] == ["scan.ply", "scan.glb", "scan.png"]
    cloud_ = trimesh.load(tmp_path / "scan.ply")
    assert isinstance(cloud_, trimesh.PointCloud) and len(cloud_.vertices) == k
    np.testing.assert_allclose(np.sort(cloud_.vertices[:, 2]), np.sort(centres[:, 2]), atol=1e-6)
    rows = read_ply_vertices(tmp_path / "scan.ply")
    np.testing.assert_allclose(rows["probability"], prob, rtol=1e-6)
    assert (rows["probability"] > 0.5).all() and (rows["temperature"] == 25.0).all()
    scene = trimesh.load(tmp_path / "scan.glb")
    (boxes,) = scene.geometry.values()
    assert len(boxes.faces) == 12 * k                                  # a box per voxel while few
    monkeypatch.setattr(cloud, "MAX_BOXES", 0)
    map_node.write_products(settings, job)
    (points,) = trimesh.load(tmp_path / "scan.glb").geometry.values()
    assert isinstance(points, trimesh.PointCloud) and len(points.vertices) == k
    # nothing occupied: an empty PLY, and no GLB (glTF has no empty scene), the old one removed
    empty = (np.zeros((0, 3)), np.zeros(0), None, ConfigurationMap(), None, 0)
    files = map_node.write_products(settings, empty)
    assert [Path(f).name for f in files] == ["scan.ply", "scan.png"] and not (tmp_path / "scan.glb").exists()
    assert len(read_ply_vertices(tmp_path / "scan.ply")) == 0


def _tiny_figure():
    from flowgraph_nodes.plot.output import new_figure
    return new_figure(1.0, 1.0)


@pytest.mark.slow
def test_node_in_a_wired_graph_writes_the_state_the_clouds_and_the_figure(load, tmp_path):
    """The whole node with the real figure (matplotlib and trimesh imports and a 3D render: a few seconds)."""
    folder = tmp_path / "project"
    folder.mkdir()
    graph = folder / "explore.yaml"
    graph.write_text("flowgraph: 1\n" + """
nodes:
  t: {type: core.timer}
  yaw: {type: core.expression, params: {expr: "30 * sin(0.1 * n)"}, in: {n: t.ticks}}
  pitch: {type: core.expression, params: {expr: "30 * cos(0.13 * n)"}, in: {n: t.ticks}}
  dir: {type: core.expression, params: {expr: "[sin(a * pi / 180), sin(b * pi / 180), sqrt(1 - sin(a * pi / 180)**2 - sin(b * pi / 180)**2)]"},
        in: {a: yaw.result, b: pitch.result}}
  dist: {type: core.expression, params: {expr: "(0.45 - 0.15) / d[2]"}, in: {d: dir.result}}
  touch: {type: core.expression, params: {expr: "a > 20"}, in: {a: yaw.result}}
  m:
    type: explore.map
    params: {path: out/scan, voxel: 0.02, bounds: [[-0.4, -0.4, 0.0], [0.4, 0.4, 0.6]], save_every: 60,
             origin: [0.0, 0.0, 0.15], stiffness: low, yaw_range: [-40, 40], pitch_range: [-40, 40]}
    in: {direction: dir.result, distance: dist.result, yaw: yaw.result, pitch: pitch.result, contact: touch.result}
""")
    g = load(str(graph))
    for _ in range(100):
        g.tick(0.02)
    assert g.status("m").state == "ok", g.status("m").message
    files = g.get("m.files")                                           # from the save at tick 60
    assert [Path(f).name for f in files] == ["scan.npz", "scan.ply", "scan.glb", "scan.png"]
    assert all(Path(f).parent == folder / "out" for f in files)        # relative to the graph file
    g.close()
    width, height = png_size(folder / "out" / "scan.png")
    assert width > 800 and height > 400 and (folder / "out" / "scan.png").stat().st_size > 20_000
    assert g.status("m").state == "ok"
    grid, cfg = OccupancyGrid([-0.4, -0.4, 0.0], [0.4, 0.4, 0.6], 0.02), ConfigurationMap((-40, 40), (-40, 40), 5)
    state = load_map(str(folder / "out" / "scan.npz"), grid, cfg)
    assert len(state.series) == 100 and (state.configurations.states("low") == BLOCKED).any()
    assert np.abs(state.grid.occupied()[:, 2] - 0.45).max() <= 0.02


@pytest.mark.slow      # renders a figure (matplotlib): a second; CI runs it
def test_the_figure_is_a_png_with_one_map_per_stiffness_state(tmp_path):
    from flowgraph_nodes.explore.figure import exploration_figure
    from flowgraph_nodes.plot.output import save_figure

    m = ConfigurationMap((-40, 40), (-40, 40), 10)
    m.add("high", [0, 15, -20], [0, 15, 5], [False, True, False])
    m.add("low", [30], [-30], [True])
    pts = np.array([[0.0, 0.0, 0.45], [0.02, 0.0, 0.45], [0.2, 0.0, 0.3]])
    fig = exploration_figure(pts, voxel=0.02, bounds=[[-0.4, -0.4, 0], [0.4, 0.4, 0.6]], configurations=m,
                             path=[[0, 0, 0.15], [0.01, 0, 0.16]])
    maps = [ax for ax in fig.axes if ax.name != "3d" and ax.get_label() != "<colorbar>"]
    assert [ax.get_title().split("\n")[0] for ax in maps] == ["stiffness high", "stiffness low"]
    assert maps[0].get_title().split("\n")[1] == "2 reachable, 1 blocked, 61 unexplored"
    (files,) = [save_figure(fig, tmp_path / "fig", ["png"])]
    width, height = png_size(files[0])
    assert width > 800 and height > 400 and Path(files[0]).stat().st_size > 10_000


@pytest.mark.slow
def test_background_writes_the_clouds_and_the_figure_in_a_worker(load, tmp_path):
    g = load(map_graph(tmp_path / "bg", ", save_every: 10, background: true"))
    drive(g, readings(25))
    assert g.get("m.files")[0] == str(tmp_path / "bg.npz")            # the state is written in the tick
    g.close()                                                          # waits for the worker's last drawing
    assert g.status("m").state == "ok", g.status("m").message
    for suffix in ("npz", "ply", "glb", "png"):
        assert (tmp_path / f"bg.{suffix}").stat().st_size > 0
    png_size(tmp_path / "bg.png")
    assert len(read_ply_vertices(tmp_path / "bg.ply")) > 5
