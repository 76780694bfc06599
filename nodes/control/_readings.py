"""Readings at the control nodes' ports: one number, a flag, a vector, a clock; bad ones named by port.

The control nodes take their inputs with list access (a list arriving does not run them once per
item, which would corrupt their state) and check them here: a value of the wrong kind is a
ValueError whose message starts with ``input '<port>'``; a number that is not finite is returned
as it is, for the node to treat as a missing reading.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["number", "flag", "vector", "Clock", "brief"]


def brief(value: Any) -> str:
    """A value's repr cut to 60 characters, for error messages about bad inputs."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def number(value: Any, port: str) -> float | None:
    """One number as a float (None stays None; non-finite numbers are kept); else ValueError naming the port.

    >>> number(3, "distance"), number(None, "distance"), number([0.5], "distance")
    (3.0, None, 0.5)
    >>> number("far", "distance")
    Traceback (most recent call last):
    ...
    ValueError: input 'distance': expected a number, got 'far'
    """
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"input '{port}': expected a number, got the flag {bool(value)}")
    if isinstance(value, (int, np.integer)):
        try:
            return float(value)
        except OverflowError:
            return math.inf if value > 0 else -math.inf
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, (list, tuple, np.ndarray)):
        try:
            arr = value.ravel() if isinstance(value, np.ndarray) else np.asarray(value, dtype=object).ravel()
        except (TypeError, ValueError):
            raise ValueError(f"input '{port}': expected a number, got {brief(value)}") from None
        if arr.size != 1:
            raise ValueError(f"input '{port}': expected one number, got {arr.size} values")
        return number(arr[0].item() if isinstance(arr[0], np.generic) else arr[0], port)
    raise ValueError(f"input '{port}': expected a number, got {brief(value)}")


def flag(value: Any, port: str) -> bool:
    """A flag: None is false, a number is true when not zero (nan: true); else ValueError naming the port.

    >>> flag(None, "stale"), flag(True, "stale"), flag(0, "stale"), flag(float("nan"), "stale")
    (False, True, False, True)
    """
    if value is None:
        return False
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    try:
        v = number(value, port)
    except ValueError:
        raise ValueError(f"input '{port}': expected true or false, got {brief(value)}") from None
    return bool(v != 0.0)    # nan != 0: an unknown flag counts as set


def vector(value: Any, port: str) -> np.ndarray | None:
    """A 1-D float array (None and empty: None); non-finite entries are kept; else ValueError naming the port.

    >>> vector([1, 2.5], "tensions_model").tolist(), vector(None, "tensions_model"), vector([], "t")
    ([1.0, 2.5], None, None)
    >>> vector(["0"], "tensions_model")
    Traceback (most recent call last):
    ValueError: input 'tensions_model': expected a list of numbers, got ['0']
    """
    if value is None:
        return None
    if isinstance(value, (str, bytes, dict)) or isinstance(value, (bool, np.bool_)):
        raise ValueError(f"input '{port}': expected a list of numbers, got {brief(value)}")
    try:
        with np.errstate(all="ignore"):
            raw = np.asarray(value)
            # numpy would read "0" as 0.0: text is not a number on a wire
            if raw.dtype.kind in "US" or (raw.dtype.kind == "O" and any(isinstance(x, (str, bytes))
                                                                         for x in raw.ravel())):
                raise TypeError("text")
            arr = np.array(value, dtype=float).ravel()
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"input '{port}': expected a list of numbers, got {brief(value)}") from None
    if isinstance(value, np.ndarray) and value.dtype.kind == "b":
        raise ValueError(f"input '{port}': expected a list of numbers, got flags {brief(value)}")
    return arr if arr.size else None


class Clock:
    """A node's time: the ``time`` input while it is finite and does not run backwards, else the ticks' dt.

    :meth:`step` takes the ``time`` reading (or None) and returns (dt, now): ``dt >= 0`` is finite and
    ``now`` (the node's own time, for its history) only ever increases.  :meth:`tick` adds an engine
    tick's dt, used for the steps where the input gives no usable time.

    >>> c = Clock()
    >>> c.step(10.0), c.step(10.5), c.step(float("nan")), c.step(11.0)
    ((0.0, 10.0), (0.5, 10.5), (0.0, 10.5), (0.5, 11.0))
    """

    def __init__(self) -> None:
        self.now: float | None = None
        self._last_input: float | None = None
        self._ticked = 0.0

    def tick(self, dt: float) -> None:
        if math.isfinite(dt) and dt > 0:
            self._ticked += dt

    def step(self, time: float | None) -> tuple[float, float]:
        ticked, self._ticked = self._ticked, 0.0
        usable = time is not None and math.isfinite(time)
        if self.now is None:                       # the first step
            self.now = float(time) if usable else 0.0
            self._last_input = float(time) if usable else None
            return 0.0, self.now
        dt = ticked
        if usable:
            last = self._last_input
            if last is not None:
                d = time - last
                if math.isfinite(d) and d >= 0.0:
                    dt = d
            self._last_input = float(time)
        if not math.isfinite(self.now + dt):
            dt = 0.0
        self.now += dt
        return dt, self.now
