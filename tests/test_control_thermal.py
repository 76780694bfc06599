"""control.thermal_track (nodes/control/thermal.py) in a closed loop with a synthetic world.

The world (here only; the sensor model of the live package is separate): an MLX90614xAA-like
thermometer, 90 deg field of view, reads ``ambient + (T_target - ambient) * coverage`` with
``coverage`` the target disc's solid angle over the field of view's cone (at most 1), falling off
as a Gaussian of the angle between the sensor axis and the target's direction, half of it at
fov / 2 off axis; Gaussian noise of 0.02 degC and the part's 0.02 K steps.  The robot reaches the
commanded yaw and pitch with a first-order lag of 0.1 s, and the tracker is given the pose reached.
Ticks of 20 ms (50 Hz).

The numbers the tests hold the tracker to, with its defaults (a +-30 deg workspace, a spiral scan
of 20 deg turns at 30 deg/s): a 60 degC target of 12 deg angular radius at 22 degC ambient (a
2.8 degC bump in the reading) 59 deg from the start is centred (the dither's centre) to within
2 deg in 750 ticks (15 s, about 9.6 s of which is the scan) and stays within 2 deg; a target moving
at 1 deg/s is followed within 3 deg; a target that disappears is lost within 30 ticks and re-scanned.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import flowgraph
from flowgraph_nodes.control.thermal import fov_sigma, scan_path

DT = 0.02
AMBIENT = 22.0


def direction(yaw: float, pitch: float) -> np.ndarray:
    """The unit axis of a yaw and pitch (deg): tilt hypot(yaw, pitch) toward atan2(pitch, yaw)."""
    a, b = math.radians(yaw), math.radians(pitch)
    tilt, toward = math.hypot(a, b), math.atan2(b, a)
    return np.array([math.sin(tilt) * math.cos(toward), math.sin(tilt) * math.sin(toward), math.cos(tilt)])


class World:
    """Targets (yaw, pitch, degC, angular radius deg) as a function of time, and the thermometer."""

    def __init__(self, targets, fov=90.0, noise=0.02, seed=0):
        self.targets = targets if callable(targets) else (lambda t: targets)
        self.fov = fov
        self.noise = noise
        self.rng = np.random.default_rng(seed)

    def reading(self, t: float, yaw: float, pitch: float) -> float:
        axis = direction(yaw, pitch)
        sigma = math.radians(fov_sigma(self.fov))
        T = AMBIENT
        for ty, tp, temp, radius in self.targets(t):
            off = math.acos(min(1.0, float(axis @ direction(ty, tp))))
            coverage = min(1.0, (1 - math.cos(math.radians(radius))) / (1 - math.cos(math.radians(self.fov / 2))))
            T += (temp - AMBIENT) * coverage * math.exp(-off ** 2 / (2 * sigma ** 2))
        T += self.rng.normal(0.0, self.noise)
        return round(T / 0.02) * 0.02


class Loop:
    """The tracker in a graph, the robot's lag, the world: one step() per tick."""

    def __init__(self, world: World, start=(-28.0, 25.0), tau=0.1, **params):
        self.g = flowgraph.load({"flowgraph": 1, "nodes": {"tr": {"type": "control.thermal_track", "params": params}}})
        self.world, self.pose, self.tau, self.t = world, np.array(start, float), tau, 0.0
        self.node = self.g.scheduler.instances[self.g.scheduler.position["tr"]]

    def step(self, **extra):
        T = self.world.reading(self.t, *self.pose)
        inputs = {"temperature": T, "yaw": float(self.pose[0]), "pitch": float(self.pose[1]), "time": self.t, **extra}
        for port, value in inputs.items():
            self.g.set(f"tr.{port}", value)
        self.g.tick(DT)
        st_ = self.g.status("tr")
        assert st_.state == "ok", st_.message
        cmd = np.array([self.g.get("tr.yaw_command"), self.g.get("tr.pitch_command")])
        assert np.all(np.isfinite(cmd)) and np.all(np.abs(cmd) <= 30.0 + 1e-9)
        self.pose = self.pose + (cmd - self.pose) * (1 - math.exp(-DT / self.tau))
        self.t += DT
        return self.g.get("tr.mode")

    def off_target(self, target) -> float:
        """Degrees between the dither's centre and the target's direction."""
        c = self.node._centre
        return math.degrees(math.acos(min(1.0, float(direction(*c) @ direction(*target[:2])))))

    def close(self):
        self.g.close()


HOT = (18.0, -12.0, 60.0, 12.0)


def test_the_scan_patterns_cover_the_ranges():
    """Every point of the workspace is within half a row of the raster, and within a turn of the
    spiral (its farthest points are the corners, which the last turns pass outside the ranges)."""
    grid = np.stack(np.meshgrid(np.linspace(-30, 30, 25), np.linspace(-30, 30, 25)), -1).reshape(-1, 2)

    def gap(points):
        dense = np.concatenate([np.linspace(a, b, 40) for a, b in zip(points[:-1], points[1:])])
        return max(np.min(np.hypot(*(dense - p).T)) for p in grid)

    raster = scan_path("raster", (-30, 30), (-30, 30), 20)
    assert raster[:, 1].tolist() == [-30, -30, -10, -10, 10, 10, 30, 30]
    assert gap(raster) <= 10.1                        # (the check samples each segment 40 times)
    spiral = scan_path("spiral", (-30, 30), (-30, 30), 20)
    assert np.all(np.abs(spiral) <= 30) and spiral[0].tolist() == [0.0, 0.0]
    assert gap(spiral) <= 20.0


def test_centres_a_target_from_far_away_and_stays_centred():
    loop = Loop(World([HOT]))
    try:
        modes = [loop.step() for _ in range(750)]
        assert modes[0] == "scan" and "approach" in modes
        tracking = modes.index("track")
        assert 400 < tracking < 560                           # the scan: about 9.6 s, then the approach
        assert loop.off_target(HOT) < 2.0
        worst = 0.0
        for _ in range(500):                                   # 10 s more
            assert loop.step() == "track"
            worst = max(worst, loop.off_target(HOT))
        assert worst < 2.0
        assert abs(loop.g.get("tr.ambient_estimate") - AMBIENT) < 0.3
        best = loop.g.get("tr.best")
        assert math.hypot(best[0] - HOT[0], best[1] - HOT[1]) < 3.0 and loop.g.get("tr.error") < 3.0
    finally:
        loop.close()


def test_the_raster_scan_centres_the_target_too():
    loop = Loop(World([HOT], seed=3), pattern="raster")
    try:
        for _ in range(900):
            loop.step()
        assert loop.g.get("tr.mode") == "track" and loop.off_target(HOT) < 2.0
    finally:
        loop.close()


def test_follows_a_slowly_moving_target():
    def moving(t):          # still for 15 s, then round a circle of 10 deg radius at 1 deg/s
        a = max(0.0, t - 15.0) / 10.0
        return [(8.0 + 10.0 * math.cos(a), -12.0 + 10.0 * math.sin(a), 60.0, 12.0)]

    loop = Loop(World(moving, seed=1))
    try:
        for _ in range(750):
            loop.step()
        worst = 0.0
        for _ in range(1250):                                  # 25 s of motion, 25 deg of arc
            assert loop.step() == "track"
            worst = max(worst, loop.off_target(moving(loop.t)[0]))
        assert worst < 3.0
    finally:
        loop.close()


def test_a_target_that_disappears_is_lost_and_rescanned_and_found_again():
    present = {"on": True}
    loop = Loop(World(lambda t: [HOT] if present["on"] else [], seed=2))
    try:
        for _ in range(750):
            loop.step()
        assert loop.g.get("tr.mode") == "track"
        present["on"] = False
        modes = [loop.step() for _ in range(40)]
        assert "lost" in modes and modes.index("lost") <= 30       # lost_ticks = 25 near-ambient readings
        assert modes[modes.index("lost") + 1] == "scan" and loop.g.get("tr.scans") == 2
        present["on"] = True
        modes = [loop.step() for _ in range(800)]
        assert modes[-1] == "track" and loop.off_target(HOT) < 2.0
    finally:
        loop.close()


def test_nothing_warm_in_view_keeps_scanning():
    loop = Loop(World([]))
    try:
        modes = [loop.step() for _ in range(1200)]
        assert "track" not in modes and "approach" not in modes and modes.count("lost") >= 2
        assert loop.g.get("tr.scans") >= 3
    finally:
        loop.close()


CUP, HAND = (-22.0, 0.0, 60.0, 20.0), (22.0, 5.0, 35.0, 20.0)


@pytest.mark.parametrize("target, expected", [(35.0, HAND), (None, CUP)], ids=["35 degC: the hand", "warmest: the cup"])
def test_a_target_temperature_picks_the_region_of_that_temperature_not_the_warmest(target, expected):
    """A narrower sensor (35 deg) sees a 60 degC cup and a 35 degC hand, each filling its field of view
    when centred; asked for 35 degC it centres the hand (the cup's tail shifts the reading's peak by
    about 2 deg toward the cup); asked for nothing, the cup."""
    loop = Loop(World([CUP, HAND], fov=35.0), start=(0.0, -25.0), fov=35.0, step=10.0, dither=2.5)
    try:
        extra = {} if target is None else {"target_temperature": target}
        for _ in range(1400):
            loop.step(**extra)
        assert loop.g.get("tr.mode") == "track"
        assert loop.off_target(expected[:2]) < 3.0
        if target is not None:
            assert abs(loop.g.get("tr.best")[2] - target) < 2.0
    finally:
        loop.close()


def test_stale_and_garbled_readings_are_ignored():
    """Every third reading stale, every seventh a nan, every eleventh a nonsense temperature: still centred."""
    loop = Loop(World([HOT], seed=5))
    try:
        for k in range(1000):
            extra = {"stale": k % 3 == 0}
            if k % 7 == 0:
                extra["temperature"] = math.nan
            if k % 11 == 0:
                extra["temperature"] = 1e6
            T = loop.world.reading(loop.t, *loop.pose)
            loop.g.set("tr.temperature", extra.pop("temperature", T))
            loop.g.set("tr.stale", extra["stale"])
            loop.g.set("tr.yaw", float(loop.pose[0]))
            loop.g.set("tr.pitch", float(loop.pose[1]))
            loop.g.tick(DT)
            assert loop.g.status("tr").state == "ok"
            cmd = np.array([loop.g.get("tr.yaw_command"), loop.g.get("tr.pitch_command")])
            loop.pose = loop.pose + (cmd - loop.pose) * (1 - math.exp(-DT / loop.tau))
            loop.t += DT
        assert loop.g.get("tr.mode") == "track" and loop.off_target(HOT) < 2.0
    finally:
        loop.close()


# --------------------------------------------------------------------------
# bad input: an error naming the port, or a finite command inside the ranges
# --------------------------------------------------------------------------

PORTS = ("temperature", "yaw", "pitch", "target_temperature", "stale", "time")
numbers = st.floats(allow_nan=True, allow_infinity=True) | st.integers(-10 ** 400, 10 ** 400) | st.none() | \
    st.floats(-40, 80)
junk = st.text(max_size=5) | st.lists(st.floats(), min_size=2, max_size=3) | st.booleans()


def wired_graph():
    """Inputs wired from core.value nodes (not coerced); a small workspace, so the modes come round fast."""
    nodes = {f"v_{p}": {"type": "core.value", "params": {"value": None}} for p in PORTS}
    nodes["tr"] = {"type": "control.thermal_track", "in": {p: f"v_{p}.value" for p in PORTS},
                   "params": {"yaw_range": [-4.0, 4.0], "pitch_range": [-3.0, 3.0], "step": 2.0, "speed": 200.0,
                              "lost_ticks": 2, "period": 0.1, "min_contrast": 0.05}}
    return flowgraph.load({"flowgraph": 1, "nodes": nodes})


READINGS = {p: numbers for p in PORTS} | {"stale": st.booleans() | numbers,
                                          "dt": st.sampled_from([0.0, 0.02, 0.5, math.nan])}


@given(st.lists(st.fixed_dictionaries(READINGS), min_size=1, max_size=20),
       st.lists(st.tuples(st.sampled_from(PORTS[:4] + ("time",)), junk), max_size=2))
def test_arbitrary_readings_never_raise_except_naming_a_port_and_never_give_a_non_finite_command(ticks, bad):
    g = wired_graph()
    try:
        for k, tick in enumerate(ticks):
            wrong = dict(bad) if k == len(ticks) - 1 else {}
            for port in PORTS:
                g.set(f"v_{port}.value", wrong.get(port, tick[port]))
            g.tick(tick["dt"])
            st_ = g.status("tr")
            if st_.state == "error":
                named = [p for p in PORTS if f"input '{p}'" in st_.message]
                assert named and named[0] in wrong, st_.message
                continue
            assert st_.state == "ok" and not wrong, st_.message
            y, p = g.get("tr.yaw_command"), g.get("tr.pitch_command")
            assert math.isfinite(y) and math.isfinite(p) and -4.0 <= y <= 4.0 and -3.0 <= p <= 3.0
            assert g.get("tr.mode") in ("scan", "approach", "track", "lost")
    finally:
        g.close()


def test_a_run_of_random_readings_visits_every_mode_with_finite_commands():
    """Random readings, a small workspace: the modes all come round, the command never leaves it."""
    g = wired_graph()
    rng = np.random.default_rng(0)
    seen = set()
    try:
        for k in range(3000):
            temperature = float(rng.choice([22.0, 30.0, math.nan, math.inf, -1e300])) + rng.normal(0, 0.5)
            for port, v in (("temperature", temperature), ("yaw", float(rng.uniform(-6, 6))),
                            ("pitch", float(rng.uniform(-6, 6))), ("time", k * 0.01)):
                g.set(f"v_{port}.value", v)
            g.tick(0.01)
            assert g.status("tr").state == "ok", g.status("tr").message
            seen.add(g.get("tr.mode"))
            assert -4.0 <= g.get("tr.yaw_command") <= 4.0 and -3.0 <= g.get("tr.pitch_command") <= 3.0
    finally:
        g.close()
    assert seen == {"scan", "approach", "track", "lost"}


@pytest.mark.parametrize("params, message", [
    ({"yaw_range": [10.0, -10.0]}, "param 'yaw_range'"),
    ({"step": 0.0}, "param 'step'"),
    ({"lost_fraction": 1.5}, "param 'lost_fraction'"),
    ({"ambient": -300.0}, "param 'ambient'"),
])
def test_bad_params_are_errors_naming_the_param(params, message):
    g = flowgraph.load({"flowgraph": 1, "nodes": {"tr": {"type": "control.thermal_track", "params": params}}})
    try:
        g.tick(DT)
        assert g.status("tr").state == "error" and message in g.status("tr").message
    finally:
        g.close()
