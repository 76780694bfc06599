"""Actuator nodes (``actuator.*``): ``actuator.winder`` turns tendon length changes into stepper steps and back.

A winder is a drum of radius ``r`` on a stepper motor: turning it by ``theta`` pays out (or takes
in) ``r theta`` of tendon.  Convention, as the mock board's and ``graphs/live_track.yaml``'s: a
positive ``dL`` (tendon paid out, longer) is a positive step count,

    ``theta = dL / r``,   ``steps = round(theta / (2 pi) * steps_per_rev * microsteps)``.

Requests outside the travel ``[min, max]`` (m of dL) are clamped (a flag per tendon and a warning
naming it) or refused (``on_limit: error``: the node's error names the tendon, value and limit).
Quantised steps never leave the travel either: the step range is ``[ceil(min / res), floor(max / res)]``
with ``res = 2 pi r / (steps_per_rev * microsteps)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
from numpy.typing import ArrayLike

from flowgraph.node import Input, Node, Output, Param

__all__ = ["Winder"]

_FUZZ = 1e-9     # steps: a limit that is a whole number of steps up to rounding stays reachable


@dataclass(frozen=True)
class Winder:
    """A tendon winder: drum ``radius`` (m) on a stepper of ``steps_per_rev`` full steps and ``microsteps``.

    Parameters
    ----------
    radius
        Drum radius ``r`` (m), > 0.
    steps_per_rev, microsteps
        Full steps per revolution and microsteps per step, each >= 1.
    travel
        ``(min, max)`` tendon length change (m), ``min < max``.

    Raises
    ------
    ValueError
        A parameter out of range; the message names it.

    Examples
    --------
    >>> w = Winder()
    >>> w.steps_per_turn, round(w.resolution * 1e6, 4)        # steps, um per step
    (3200, 19.635)
    >>> steps, clamped = w.to_steps([np.pi * 0.01, -0.001, 0.06])     # half a turn, -1 mm, too far
    >>> steps.tolist(), clamped.tolist()
    ([1600, -51, 2546], [False, False, True])
    """

    radius: float = 0.01
    steps_per_rev: int = 200
    microsteps: int = 16
    travel: tuple[float, float] = (-0.05, 0.05)

    def __post_init__(self) -> None:
        if not (isinstance(self.radius, (int, float)) and math.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"radius must be > 0 (m), got {self.radius!r}")
        for name in ("steps_per_rev", "microsteps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} must be a whole number >= 1, got {v!r}")
        try:
            lo, hi = (float(v) for v in self.travel)
        except (TypeError, ValueError):
            raise ValueError(f"travel must be [min, max] in metres, got {self.travel!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"travel must be [min, max] with min < max (m), got [{lo}, {hi}]")
        object.__setattr__(self, "travel", (lo, hi))

    @property
    def steps_per_turn(self) -> int:
        """Steps per drum revolution: ``steps_per_rev * microsteps``."""
        return int(self.steps_per_rev) * int(self.microsteps)

    @property
    def resolution(self) -> float:
        """Tendon length per step (m): ``2 pi r / steps_per_turn``."""
        return 2 * math.pi * self.radius / self.steps_per_turn

    @property
    def step_range(self) -> tuple[int, int]:
        """The steps within the travel: ``(ceil(min / resolution), floor(max / resolution))``."""
        lo, hi = self.travel
        return math.ceil(lo / self.resolution - _FUZZ), math.floor(hi / self.resolution + _FUZZ)

    def angle(self, dL: ArrayLike) -> np.ndarray:
        """Drum angle (rad) for a tendon length change (m): ``dL / r``."""
        return np.asarray(dL, dtype=float) / self.radius

    def outside(self, dL: ArrayLike) -> np.ndarray:
        """Where ``dL`` is outside the travel: -1 below ``min``, +1 above ``max``, 0 within."""
        d = np.asarray(dL, dtype=float)
        lo, hi = self.travel
        return np.where(d < lo, -1, np.where(d > hi, 1, 0))

    def to_steps(self, dL: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Whole steps (int64) for tendon length changes (m), clamped to the travel, and where it clamped.

        Rounds to the nearest step (ties to even).  NaN is an error (it has no step count).

        Raises
        ------
        ValueError
            If a value is not finite.
        """
        d = np.asarray(dL, dtype=float)
        if not np.all(np.isfinite(d)):
            raise ValueError(f"dL must be finite, got {d.tolist()!r}")
        lo, hi = self.step_range
        steps = np.clip(np.rint(d / self.resolution), lo, hi).astype(np.int64)
        return steps, self.outside(d) != 0

    def to_length(self, steps: ArrayLike) -> np.ndarray:
        """Tendon length change (m) of a step count: ``steps * resolution``."""
        return np.asarray(steps, dtype=float) * self.resolution


def _where(index: tuple[int, ...]) -> str:
    """``tendon 2`` (or ``sample 4, tendon 2`` in a batch) for an index into a dL array."""
    if not index:
        return "tendon 0"
    head = "".join(f"sample {i}, " for i in index[:-1])
    return f"{head}tendon {index[-1]}"


class _WinderInputs(Node):
    """The inputs of actuator.winder, of both modes (a base class: the outputs share their names)."""

    dL = Input([0.0, 0.0, 0.0], type=np.ndarray, access="list", unit="m",
               doc="to_steps: tendon length changes (positive: longer, paid out)")
    steps = Input([0, 0, 0], type=np.ndarray, access="list", doc="to_length: motor positions, whole steps")


class _WinderOutputs(_WinderInputs):
    """The outputs of actuator.winder, of both modes."""

    steps = Output(type=np.ndarray, doc="to_steps: whole steps (int), within travel")  # type: ignore[assignment]
    theta = Output(type=np.ndarray, unit="rad", doc="drum angle (to_steps: of the steps sent)")
    dL_actual = Output(type=np.ndarray, unit="m", doc="to_steps: length change of those steps (clamped, quantised)")
    clamped = Output(type=np.ndarray, doc="to_steps: per tendon, the request was outside travel")
    dL = Output(type=np.ndarray, unit="m", doc="to_length: tendon length changes")  # type: ignore[assignment]


_WINDER_PORTS = {"to_steps": (("dL",), ("steps", "theta", "dL_actual", "clamped")),
                 "to_length": (("steps",), ("dL", "theta"))}


class WinderNode(_WinderOutputs):
    """Tendon length changes (m) to winder steps and back: ``steps = dL / r / (2 pi) * steps_per_rev * microsteps``.

    ``mode: to_steps`` (input ``dL``): outputs ``steps`` (whole steps), ``theta`` (the drum angle of
    those steps), ``dL_actual`` (the length they give, after clamping and quantisation) and
    ``clamped`` (per tendon).  ``mode: to_length`` (input ``steps``): outputs ``dL`` and ``theta``.
    A positive ``dL`` (tendon paid out) is positive steps.  Outside ``travel``: ``on_limit: clamp``
    clamps with a warning per tendon, ``error`` makes the node fail naming tendon, value and limit.
    The last axis of ``dL`` is the tendon; leading axes are a batch.
    """

    type_name = "actuator.winder"
    mode = Param("to_steps", type=str, choices=tuple(_WINDER_PORTS),
                 doc="to_steps: dL in, steps out; to_length: steps in, dL out")
    radius = Param(0.01, type=float, unit="m", doc="winder drum radius r")
    steps_per_rev = Param(200, type=int, doc="full steps per motor revolution")
    microsteps = Param(16, type=int, doc="microsteps per full step")
    travel = Param([-0.05, 0.05], type=list[float], unit="m", doc="[min, max] tendon length change")
    on_limit = Param("clamp", type=str, choices=("clamp", "error"),
                     doc="outside travel: clamp (flag and warn) or error")

    @classmethod
    def ports(cls, params: Mapping[str, Any]) -> tuple[dict[str, Input], dict[str, Output]]:
        inputs, outputs = super().ports(params)
        ins, outs = _WINDER_PORTS.get(params.get("mode", "to_steps"), _WINDER_PORTS["to_steps"])
        return {k: inputs[k] for k in ins}, {k: outputs[k] for k in outs}

    def setup(self) -> None:
        p = self.params
        travel = list(p["travel"])
        if len(travel) != 2:
            raise ValueError(f"travel must be [min, max] (m), got {travel!r}")
        self.winder = Winder(radius=p["radius"], steps_per_rev=p["steps_per_rev"], microsteps=p["microsteps"],
                             travel=(travel[0], travel[1]))
        if p["mode"] not in ("to_steps", "to_length"):
            raise ValueError(f"mode must be 'to_steps' or 'to_length', got {p['mode']!r}")
        if p["on_limit"] not in ("clamp", "error"):
            raise ValueError(f"on_limit must be 'clamp' or 'error', got {p['on_limit']!r}")

    def compute(self, *inputs: Any) -> dict[str, Any]:
        w = self.winder
        if self.params["mode"] == "to_length":
            steps = np.asarray(inputs[0], dtype=float)
            if not np.all(np.isfinite(steps)) or np.any(steps != np.round(steps)):
                raise ValueError(f"input 'steps': expected whole step counts, got {steps.tolist()!r}")
            dL = w.to_length(steps)
            return {"dL": dL, "theta": w.angle(dL)}
        dL = np.asarray(inputs[0], dtype=float)
        side = w.outside(dL)
        lo, hi = w.travel
        if np.any(side != 0):
            for index in map(tuple, np.argwhere(side != 0)[:10]):   # name the first few
                value, above = float(dL[index]), side[index] > 0
                limit = f"{'max' if above else 'min'} {hi if above else lo:g} m"
                message = f"{_where(index)}: dL {value:g} m is outside the travel [{lo:g}, {hi:g}] m (beyond the {limit})"
                if self.params["on_limit"] == "error":
                    raise ValueError(message)
                self.warn(message + "; clamped")
        steps, clamped = w.to_steps(dL)
        actual = w.to_length(steps)
        return {"steps": steps, "theta": w.angle(actual), "dL_actual": actual, "clamped": clamped}
