"""The end effector's sensors as their data sheets describe them: what each outputs for a scene.

Design: a sensor model turns the geometry (a ray's distance, the temperatures in a field of view)
into what the part puts on its pins, so the mock board and the emulator's feeder see what a real
board would, ambiguity and noise included; the firmware's conversions are mirrored here only where
the mock board must report what the firmware would.

- :class:`SharpGP2Y0A21` (Sharp GP2Y0A21YK0F, 10 to 80 cm): output voltage falling with distance as
  ``V = (27.86 / d_cm) ** (1 / 1.15)`` over the range (the firmware inverts this fit of the data
  sheet's curve), peaking near 7 cm at about 3 V and falling toward 0 V closer in, so an object
  nearer than 10 cm reads like a farther one: the ambiguity the data sheet warns of.  Beyond 80 cm
  the voltage keeps falling below the firmware's 0.4 V floor ("out of range").  Gaussian noise on
  the voltage (``noise_v``, default 10 mV RMS, about 4 mm at 30 cm).
- :class:`MLX90614` (Melexis MLX90614xAA, 90 deg field of view): the object temperature is the
  radiated power over the field of view, weighted by the directional sensitivity
  ``cos(theta) ** 2`` (half sensitivity at 45 deg off axis, the data sheet's 90 deg FOV), and
  turned back into a temperature: ``T_obj = (sum w T^4 / sum w) ** (1/4)`` in kelvin (emissivity
  1).  Rays that meet nothing see the background at the ambient temperature.  The field is sampled
  by a fixed Fibonacci spiral of ``rays`` directions (1000: about 4.5 deg apart) over the cap (even in solid angle), cast
  against the scene in one vectorised call.  Noise 0.02 degC RMS (the data sheet's typical),
  quantised to the part's 0.02 K.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["SharpGP2Y0A21", "MLX90614", "firmware_distance_mm"]

#: the firmware's fit of the Sharp curve (firmware/flowgraph_fw: d_cm = K * V ** EXP within V_MIN..V_MAX)
IR_K_CM, IR_EXP, IR_V_MIN, IR_V_MAX = 27.86, -1.15, 0.4, 3.1


def firmware_distance_mm(volts: Any) -> np.ndarray:
    """The distance the firmware reports (whole mm, 0 out of range) for the sensor's voltage.

    >>> firmware_distance_mm([2.0, 0.3, 3.2]).tolist()
    [126, 0, 0]
    """
    v = np.asarray(volts, float)
    ok = (v >= IR_V_MIN) & (v <= IR_V_MAX)
    d = 10.0 * IR_K_CM * np.power(np.where(ok, v, 1.0), IR_EXP) + 0.5
    return np.where(ok, np.floor(d), 0).astype(int)


@dataclass
class SharpGP2Y0A21:
    """A Sharp GP2Y0A21-type IR distance sensor (see the module docstring)."""

    noise_v: float = 0.010
    peak_cm: float = 7.0
    peak_v: float = 3.0
    seed: int | None = 0
    rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)

    def volts(self, distance_m: Any, *, noise: bool = True) -> np.ndarray:
        """Output voltage for a distance (m; inf: nothing in front).

        >>> s = SharpGP2Y0A21()
        >>> s.volts([0.10, 0.30, 0.80], noise=False).round(3).tolist()
        [2.437, 0.938, 0.4]
        >>> bool(s.volts(0.05, noise=False) < s.volts(0.10, noise=False))   # the ambiguity below 10 cm
        True
        """
        d = np.minimum(np.asarray(distance_m, float) * 100.0, 150.0)           # cm; inf: the far floor
        d = np.where(np.isnan(d), 150.0, np.maximum(d, 0.0))
        far = (IR_K_CM / np.maximum(d, 10.0)) ** (1 / -IR_EXP)
        v10 = (IR_K_CM / 10.0) ** (1 / -IR_EXP)
        u = np.clip((d - self.peak_cm) / (10.0 - self.peak_cm), 0.0, 1.0)      # peak .. 10 cm: a smooth join
        join = self.peak_v + (v10 - self.peak_v) * (1 - np.cos(math.pi * u)) / 2
        near = self.peak_v * d / self.peak_cm                                   # below the peak: toward 0 V
        v = np.where(d >= 10.0, far, np.where(d >= self.peak_cm, join, near))
        if noise and self.noise_v > 0:
            v = v + self.rng.normal(0.0, self.noise_v, np.shape(v))
        return np.clip(v, 0.0, 5.0)

    def reported_m(self, distance_m: Any, *, noise: bool = True) -> np.ndarray:
        """What the board reports (m, 0 out of range) for a true distance: the voltage, read as the firmware reads it."""
        return firmware_distance_mm(self.volts(distance_m, noise=noise)) / 1000.0


def _fibonacci_cap(n: int, half_angle: float) -> np.ndarray:
    """n unit directions evenly spread (in solid angle) over a cap about +z of the given half angle."""
    k = np.arange(n) + 0.5
    z = 1.0 - k / n * (1.0 - math.cos(half_angle))
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    a = k * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([r * np.cos(a), r * np.sin(a), z], axis=1)


def _frame(axis: np.ndarray) -> np.ndarray:
    """A rotation (3 x 3, columns) taking +z to ``axis``."""
    z = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


@dataclass
class MLX90614:
    """An MLX90614-type IR thermometer (see the module docstring)."""

    fov_deg: float = 90.0
    rays: int = 1000
    max_off_axis_deg: float = 80.0
    noise_c: float = 0.02
    seed: int | None = 1
    rng: np.random.Generator = field(init=False, repr=False)
    _dirs: np.ndarray = field(init=False, repr=False)
    _weights: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self._dirs = _fibonacci_cap(self.rays, math.radians(self.max_off_axis_deg))
        # sensitivity cos^n with half of it at half the FOV off axis
        n = math.log(0.5) / math.log(math.cos(math.radians(self.fov_deg / 2)))
        self._weights = self._dirs[:, 2] ** n
        self._weights /= self._weights.sum()

    def object_temperature(self, scene: Any, origin: Any, axis: Any, *, noise: bool = True) -> float:
        """The object temperature (degC) the part reports, looking from ``origin`` along ``axis`` at ``scene``."""
        R = _frame(np.asarray(axis, float))
        dirs = self._dirs @ R.T
        _, hit = scene.raycast(np.broadcast_to(np.asarray(origin, float), dirs.shape), dirs)
        kelvin = scene.temperature_of(hit) + 273.15
        t = float((self._weights @ kelvin ** 4) ** 0.25) - 273.15
        if noise and self.noise_c > 0:
            t += float(self.rng.normal(0.0, self.noise_c))
        return round((t + 273.15) / 0.02) * 0.02 - 273.15     # the part's resolution, 0.02 K
