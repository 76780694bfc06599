"""The emulator's world (flowgraph_firmware.sim.feeder): the sensor feeder, without the emulator.

The feeder reads axis positions from a harness and sets its analog inputs from the mock board's
world model; a fake harness stands in for the emulator here (``tests/test_serial_sim.py`` runs the
real one).  The doctests of the firmware package run here too, as it is not under ``nodes/``.
"""
from __future__ import annotations

import doctest
import importlib
import threading

import pytest

from flowgraph_firmware.sim.feeder import SENSOR_RANGE_M, SensorFeeder, sharp_millivolts
from flowgraph_nodes.live.mockboard import MockBoard
from flowgraph_nodes.live.world import Kinematics
from polling import wait_until


class FakeHarness:
    """steps(), set_adc() and set_thermometer() as the emulated board has them."""

    def __init__(self, steps=(0, 0, 0)):
        self.position = tuple(steps)
        self.adc: dict[int, int] = {}
        self.thermometer: tuple[float, float] | None = None
        self.lock = threading.Lock()

    def set_thermometer(self, object_c, ambient_c):
        with self.lock:
            self.thermometer = (object_c, ambient_c)

    def steps(self):
        return self.position

    def set_adc(self, channel, millivolts):
        with self.lock:
            self.adc[channel] = millivolts


@pytest.mark.parametrize("module", ["flowgraph_firmware.sim.feeder", "flowgraph_firmware.sim.backend",
                                    "flowgraph_firmware.sim.fgsim"])
def test_docstring_examples(module):
    mod = importlib.import_module(module)
    result = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0


@pytest.mark.parametrize("distance", [0.10, 0.25, 0.30, 0.55, 0.80])
def test_the_firmware_reads_the_sharp_curve_back(distance):
    """PROTOCOL.md's conversion, d_cm = 27.86 V^-1.15, undoes the feeder's voltage (to the mV's rounding)."""
    volts = sharp_millivolts(distance) / 1000.0
    assert 27.86 * volts ** -1.15 / 100.0 == pytest.approx(distance, rel=2e-3)


@pytest.mark.parametrize("distance", [0.81, 1.5, float("inf"), float("nan")])
def test_beyond_the_range_is_below_the_firmware_floor(distance):
    assert sharp_millivolts(distance) < 400        # the firmware reports 0 below 0.4 V


@pytest.mark.parametrize("distance", [0.03, 0.05, 0.08])
def test_nearer_than_the_range_reads_farther(distance):
    """The data sheet's ambiguity: below 10 cm the voltage falls again, and the firmware's fit reads it as farther."""
    volts = sharp_millivolts(distance) / 1000.0
    assert 0.4 <= volts <= 3.1 and 27.86 * volts ** -1.15 / 100.0 > distance


@pytest.mark.parametrize("steps", [(0, 0, 0), (-400, 200, 200), (300, -300, 0)])
def test_the_feeder_sees_what_the_mock_board_sees(steps):
    board = MockBoard(noise=False)
    for axis, s in zip(board.axes, steps):
        axis.pos = float(s)
    feeder = SensorFeeder(FakeHarness(steps), noise=False)
    distance, _ = feeder.sense(steps)
    seen, _ = board.sense()
    in_range = SENSOR_RANGE_M[0] <= distance <= SENSOR_RANGE_M[1]
    # the board reports what the firmware reads of the Sharp sensor's voltage: whole millimetres
    assert seen == (pytest.approx(distance, abs=0.0015) if in_range else 0.0)


def test_a_warm_obstacle_in_view_sets_the_temperature():
    """A warm plate filling the thermometer's whole field of view reads its own temperature."""
    import trimesh
    plate = trimesh.creation.box((100.0, 100.0, 0.02))
    plate.apply_translation([0, 0, 0.46])
    feeder = SensorFeeder(FakeHarness(), obstacles=[(plate, 37.0)], kinematics=Kinematics(), temperature=20.0,
                          noise=False)
    distance, temperature = feeder.sense((0, 0, 0))
    assert distance == pytest.approx(0.30) and temperature == pytest.approx(37.0, abs=0.02)


def test_the_thread_sets_the_analog_inputs():
    harness = FakeHarness((0, 0, 0))
    feeder = SensorFeeder(harness, period=0.005, temperature=25.3).start()
    try:
        wait_until(lambda: harness.adc and harness.thermometer, what="the IR input and the thermometer set")
        # the Sharp sensor's voltage with its data-sheet noise (10 mV RMS), the thermometer's object and ambient
        assert harness.adc[0] == pytest.approx(sharp_millivolts(0.30), abs=60) and set(harness.adc) == {0}
        assert harness.thermometer == (pytest.approx(25.3, abs=0.1), 25.3)
    finally:
        feeder.stop()
    feeder.stop()                                     # idempotent
