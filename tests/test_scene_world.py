"""The simulated world: scene files, the data-sheet sensor models, the arm's contact, and one world for all back-ends."""
from __future__ import annotations

import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

import flowgraph
from flowgraph_nodes.live.scene import Scene, SceneError, SceneObject, load_scene, parse_scene
from flowgraph_nodes.live.sensors import MLX90614, SharpGP2Y0A21, firmware_distance_mm
from flowgraph_nodes.live.world import Kinematics, World


def write(tmp_path, text, name="scene.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text), encoding="utf-8")
    return p


# ------------------------------------------------------------------------------------------ scene files
def test_a_scene_file_places_primitives_and_meshes(tmp_path):
    trimesh.creation.box((0.1, 0.1, 0.1)).export(tmp_path / "cube.stl")
    p = write(tmp_path, """\
        scene: 1
        ambient: 20
        objects:
          - {name: wall, box: [0.6, 0.02, 0.4], position: [0, 0.2, 0.2]}
          - {name: ball, sphere: 0.05, position: [0.3, 0, 0.3], temperature: 40}
          - {name: can, cylinder: {radius: 0.03, height: 0.1}, position: [0, -0.3, 0.05], rotation: [90, 0, 0]}
          - {name: cube, mesh: cube.stl, scale: 2, position: [0, 0, 1]}
        """)
    s = load_scene(p)
    assert [o.name for o in s.objects] == ["wall", "ball", "can", "cube"] and s.ambient == 20
    assert np.allclose(s.objects[0].mesh.bounds, [[-0.3, 0.19, 0.0], [0.3, 0.21, 0.4]])
    assert s.objects[1].temperature == 40 and s.objects[0].temperature is None
    # rotated 90 deg about x: the cylinder's axis lies along y
    ext = s.objects[2].mesh.extents
    assert ext[1] == pytest.approx(0.1) and ext[2] == pytest.approx(0.06, abs=1e-3)
    assert np.allclose(s.objects[3].mesh.bounds, [[-0.1, -0.1, 0.9], [0.1, 0.1, 1.1]])


@pytest.mark.parametrize("body, line, field, words", [
    ("  - {name: w, box: [0.6, -1, 0.4]}\n", 3, "objects.0.box", "must be > 0"),
    ("  - {name: w, box: [1, 1, 1], colour: red}\n", 3, "objects.0.colour", "unknown key"),
    ("  - {name: w, sphere: 0.1, temperature: hot}\n", 3, "objects.0.temperature", "temperature"),
    ("  - {name: w, sphere: 0.1, box: [1, 1, 1]}\n", 3, "objects.0", "exactly one of"),
    ("  - {name: w, mesh: missing.stl}\n", 3, "objects.0.mesh", "cannot read"),
    ("  - {name: w, sphere: 0.1}\n  - {name: w, sphere: 0.2, position: [0, 0]}\n", 4, "objects.1.position", "3 finite"),
])
def test_a_bad_scene_names_file_line_and_field(tmp_path, body, line, field, words):
    p = write(tmp_path, "scene: 1\nobjects:\n" + body)
    with pytest.raises(SceneError) as e:
        load_scene(p)
    err = next(x for x in e.value.errors if x.field == field)
    assert err.location.file == str(p) and err.location.line == line and words in err.message


def test_a_missing_or_unversioned_scene_is_refused(tmp_path):
    with pytest.raises(SceneError, match="cannot read the scene file"):
        load_scene(tmp_path / "nope.yaml")
    with pytest.raises(SceneError, match="'scene: 1' is required"):
        load_scene(write(tmp_path, "objects: []\n"))
    with pytest.raises(SceneError, match="mapping"):
        load_scene(write(tmp_path, "- 1\n"))


@settings(max_examples=150, deadline=None)
@given(st.recursive(st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=5),
                    lambda c: st.lists(c, max_size=4) | st.dictionaries(
                        st.sampled_from(["name", "box", "sphere", "cylinder", "position", "rotation", "temperature",
                                         "scale", "objects", "scene", "radius", "height", "x"]), c, max_size=5),
                    max_leaves=20))
def test_any_parsed_data_gives_a_scene_or_a_scene_error(data):
    """Whatever a user writes, the reader answers with a scene or located errors, never a crash."""
    try:
        scene = parse_scene({"scene": 1, "objects": data} if not isinstance(data, dict) else data)
    except SceneError as exc:
        assert exc.errors and all(e.message for e in exc.errors)
    else:
        assert isinstance(scene, Scene)


# ------------------------------------------------------------------------------------------ rays
def test_rays_against_a_box_match_the_closed_form():
    box = trimesh.creation.box((0.2, 0.2, 0.2))
    box.apply_translation([0, 0, 0.5])
    s = Scene((SceneObject("box", box, 50.0),), ambient=20.0)
    rng = np.random.default_rng(3)
    o = np.zeros((200, 3))
    d = rng.normal(size=(200, 3))
    d[:, 2] = np.abs(d[:, 2]) + 2.0
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    dist, hit = s.raycast(o, d)
    # the bottom face z = 0.4: hit when the ray crosses it within |x|, |y| <= 0.1
    t = 0.4 / d[:, 2]
    xy = t[:, None] * d[:, :2]
    bottom = (np.abs(xy) <= 0.1).all(axis=1)
    assert np.allclose(dist[bottom], t[bottom])
    assert (hit[bottom] == 0).all()
    assert s.temperature_of(hit).tolist() == [50.0 if h >= 0 else 20.0 for h in hit]


def test_a_polyline_through_an_object_hits_it():
    box = trimesh.creation.box((0.2, 0.2, 0.2))
    s = Scene((SceneObject("box", box),))
    assert s.segments_hit([[-1, 0, 0], [1, 0, 0]])
    assert not s.segments_hit([[-1, 0, 0], [-0.5, 0, 0], [-0.5, 1, 0]])


# ------------------------------------------------------------------------------------------ sensors
@pytest.mark.parametrize("cm, volts", [(10, 2.3), (20, 1.3), (30, 0.9), (40, 0.75), (50, 0.6), (80, 0.4)])
def test_the_distance_sensor_follows_the_data_sheet_curve(cm, volts):
    """GP2Y0A21YK0F data sheet, output voltage vs distance (white paper, typical): within 10 %."""
    assert float(SharpGP2Y0A21().volts(cm / 100, noise=False)) == pytest.approx(volts, rel=0.10)


def test_nearer_than_ten_centimetres_reads_as_farther():
    s = SharpGP2Y0A21()
    v = s.volts(np.linspace(0.02, 0.095, 20), noise=False)
    reported = firmware_distance_mm(v) / 1000
    assert (reported > np.linspace(0.02, 0.095, 20)).all()        # the data sheet's ambiguity
    assert float(s.volts(0.07, noise=False)) == pytest.approx(3.0)  # the peak


def test_the_distance_noise_has_the_stated_spread():
    s = SharpGP2Y0A21(noise_v=0.01, seed=5)
    v = s.volts(np.full(4000, 0.3))
    assert v.std() == pytest.approx(0.01, rel=0.1) and v.mean() == pytest.approx(s.volts(0.3, noise=False), abs=1e-3)


def _wall_scene(temperature, ambient=20.0, size=200.0, z=0.5, x0=None):
    plate = trimesh.creation.box((size, size, 0.01))
    if x0 is not None:                                       # a half plane: only x > x0
        plate = trimesh.creation.box((size / 2, size, 0.01))
        plate.apply_translation([x0 + size / 4, 0, 0])
    plate.apply_translation([0, 0, z])
    return Scene((SceneObject("plate", plate, temperature),), ambient)


def test_the_thermometer_reads_a_warm_wall_filling_its_view():
    t = MLX90614().object_temperature(_wall_scene(45.0), [0, 0, 0], [0, 0, 1], noise=False)
    assert t == pytest.approx(45.0, abs=0.02)


def test_a_half_filled_view_mixes_the_radiated_power():
    """A hot half plane through the axis fills half the (symmetric) field: T^4 averages, in kelvin."""
    t = MLX90614().object_temperature(_wall_scene(60.0, x0=0.0), [0, 0, 0], [0, 0, 1], noise=False)
    expected = ((333.15 ** 4 + 293.15 ** 4) / 2) ** 0.25 - 273.15
    assert t == pytest.approx(expected, abs=0.6)


def test_a_small_target_counts_by_its_share_of_the_sensitivity():
    """A sphere subtending half angle rho on the axis: weight (1 - cos^3 rho) / (1 - cos^3 80 deg) of cos^2."""
    mlx = MLX90614(rays=2000)
    rho = math.radians(25)
    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.5 * math.sin(rho))
    ball.apply_translation([0, 0, 0.5])
    s = Scene((SceneObject("ball", ball, 80.0),), 20.0)
    share = (1 - math.cos(rho) ** 3) / (1 - math.cos(math.radians(80)) ** 3)
    expected = (share * 353.15 ** 4 + (1 - share) * 293.15 ** 4) ** 0.25 - 273.15
    t = mlx.object_temperature(s, [0, 0, 0], [0, 0, 1], noise=False)
    assert t == pytest.approx(expected, abs=0.5)
    # looking away: ambient
    assert mlx.object_temperature(s, [0, 0, 0], [0, 0, -1], noise=False) == pytest.approx(20.0, abs=0.02)


# ------------------------------------------------------------------------------------------ contact
def _box_world(centre, size=(0.2, 0.2, 0.05)):
    box = trimesh.creation.box(size)
    box.apply_translation(centre)
    return World(Scene((SceneObject("box", box),)), noise=False)


def test_the_arm_is_pushed_back_by_an_object_in_its_way():
    kin = Kinematics()
    steps = [-2500, 1250, 1250]                  # bends toward +x (tendon 0 shortened)
    free_tip, _ = kin.tip(steps)
    assert free_tip[0] > 0.05
    w = _box_world([free_tip[0] + 0.1 - 0.02, 0, free_tip[2]])     # the box's near face 2 cm short of the tip
    tip, _, contact, c = w.reached(steps)
    assert contact and 0 < c < 1
    theta, phi, arc = kin.bend(steps)
    assert not w.scene.segments_hit(kin.backbone(c * theta, phi, arc))           # the reached arc is free
    assert w.scene.segments_hit(kin.backbone(min(1.0, c + 1e-3) * theta, phi, arc))  # a little more is not
    assert tip[0] < free_tip[0]


def test_without_an_object_in_the_way_the_arm_reaches_the_command():
    w = _box_world([0, 0, 2.0])
    tip, _, contact, c = w.reached([-2500, 1250, 1250])
    assert not contact and c == 1.0 and tip.tolist() == pytest.approx(Kinematics().tip([-2500, 1250, 1250])[0].tolist())


def test_the_sensors_look_from_the_reached_pose():
    w = World(noise=False)                       # the default plate, underside 0.45 m up
    r = w.sense([0, 0, 0])
    assert r.distance == pytest.approx(0.30) and r.reported == pytest.approx(0.30, abs=0.0015) and not r.contact


@pytest.mark.slow
def test_a_world_loads_its_compiled_ray_query_in_the_thread_that_makes_it():
    """A board's thread must not be the first to need the kernel: it would take (or wait on) numba's compiler
    lock while the graph's first tick compiles, and answer late enough to time out."""
    code = ("from flowgraph_nodes.live import scene, world\n"
            "assert not scene._moller_trumbore.signatures\n"
            "world.World()\n"
            "assert scene._moller_trumbore.signatures, 'not loaded'\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr


# ------------------------------------------------------------------------------------------ one world
def test_a_mock_board_runs_in_the_scene_its_nodes_name(tmp_path):
    p = write(tmp_path, """\
        scene: 1
        ambient: 21
        objects:
          - {name: shelf, box: [1, 1, 0.02], position: [0, 0, 0.36], temperature: 30}
        """)
    g = flowgraph.load(textwrap.dedent(f"""\
        flowgraph: 1
        nodes:
          sense: {{type: sensor.in, params: {{device: "mock:scene-test", scene: {p}}}}}
          home: {{type: core.value, params: {{value: [0, 0, 0]}}}}
          out: {{type: serial.out, params: {{device: "mock:scene-test", scene: {p}}}, in: {{steps: home.value}}}}
        outputs: {{distance: sense.distance, temperature: sense.temperature, world: sense.world}}
        """))
    try:
        import time
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            g.tick(0.02)
            if g.outputs["distance"] > 0:
                break
            time.sleep(0.02)
        # the shelf's underside at 0.35 m, the straight arm's tip at 0.15 m
        assert g.outputs["distance"] == pytest.approx(0.20, abs=0.01)
        assert 25 < g.outputs["temperature"] <= 30.1
        assert [o.name for o in g.outputs["world"].objects] == ["shelf"]
    finally:
        g.close()


def test_two_nodes_naming_different_scenes_for_one_board_are_refused(tmp_path):
    a = write(tmp_path, "scene: 1\nobjects: []\n", "a.yaml")
    b = write(tmp_path, "scene: 1\nobjects: []\n", "b.yaml")
    g = flowgraph.load(textwrap.dedent(f"""\
        flowgraph: 1
        nodes:
          one: {{type: sensor.in, params: {{device: "mock:two-scenes", scene: {a}}}}}
          two: {{type: sensor.in, params: {{device: "mock:two-scenes", scene: {b}}}}}
        """))
    try:
        g.solve()
        problems = g.problems
        assert any("scene" in st.message and st.state == "error" for st in problems.values()), problems
    finally:
        g.close()


def test_the_scene_load_node_feeds_the_physics_collide_goal(tmp_path):
    p = write(tmp_path, "scene: 1\nobjects:\n  - {name: b, box: [0.2, 0.2, 0.2], position: [0, 0, 1]}\n")
    g = flowgraph.load(textwrap.dedent(f"""\
        flowgraph: 1
        nodes:
          world: {{type: scene.load, params: {{path: {p}}}}}
          first: {{type: core.value, params: {{value: [0]}}}}
          hit: {{type: goals.collide, in: {{indices: first.value, meshes: world.meshes}}}}
        outputs: {{goal: hit.goal, names: world.names}}
        """))
    with g:
        g.solve()
        assert g.outputs["names"] == ["b"] and g.outputs["goal"] is not None


# ------------------------------------------------------------------------------------------ command line
SCENE_NODE = '''
from flowgraph import Node, Output, Param

class SceneParam(Node):
    type_name = "scn.param"
    scene = Param("", type=str)
    name = Output(type=str)

    def compute(self):
        return self.params["scene"]
'''


def test_run_scene_sets_every_scene_param_to_the_absolute_path(tmp_path, capsys, monkeypatch):
    """``--scene`` is a path as typed, from the working directory, not from the graph file's folder."""
    from flowgraph.cli import main
    (tmp_path / "scn.py").write_text(SCENE_NODE)
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "g.yaml").write_text("flowgraph: 1\nnodes:\n  a: {type: scn.param}\noutputs: {a: a.name}\n")
    monkeypatch.chdir(tmp_path)
    assert main(["run", "sub/g.yaml", "--nodes", "scn.py", "--scene", "rooms/lab.yaml"]) == 0
    assert f"a = {tmp_path / 'rooms' / 'lab.yaml'}" in capsys.readouterr().out


def test_the_mock_board_command_refuses_a_bad_scene_naming_its_line(tmp_path, capsys):
    from flowgraph_nodes.live.mockboard import main as mock_board
    bad = write(tmp_path, "scene: 1\nobjects:\n  - {name: w, box: [1, 1]}\n")
    assert mock_board(["--scene", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:3:" in err and "box" in err
