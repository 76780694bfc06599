"""Port parsing shared by the goal nodes: positions, particle indices or node names, index pairs,
rest lengths measured from the points, and the goal output every goal node has.

Units are SI: metres, newtons, pascals; angles in radians.  Where a rest length is not given
(NaN), it is the current length in ``points`` divided by ``1 + prestrain``: a member made in
place is unstressed, and a positive prestrain makes it pull.  Messages name the port.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from flowgraph.node import Input, Output

from ..structure.model import Structure
from .goal import Goal

__all__ = ["positions", "indices", "pairs", "rest_lengths", "check_range", "anchor_targets", "GOAL_OUTPUT",
           "POINTS_INPUT"]


def positions(points: Any, structure: Structure | None = None, port: str = "points") -> np.ndarray | None:
    if points is not None and not (isinstance(points, (list, tuple)) and len(points) == 0):
        x = np.asarray(points, dtype=float)
        if x.ndim != 2 or x.shape[1] != 3:
            raise ValueError(f"input '{port}': expected an N x 3 array of positions, got shape {x.shape}")
        return x
    if structure is not None:
        return np.asarray(structure.positions)
    return None


def indices(value: Any, port: str, structure: Structure | None = None, n: int | None = None) -> np.ndarray:
    """Particle indices from integers or (with a structure) node names."""
    if isinstance(value, str):
        value = [value]
    if isinstance(value, (list, tuple)) and value and all(isinstance(v, str) for v in value):
        if structure is None:
            raise ValueError(f"input '{port}': node names need a 'structure' input to look them up")
        try:
            value = [structure.index(v) for v in value]
        except KeyError as exc:
            raise ValueError(f"input '{port}': {exc.args[0]}") from None
    arr = np.asarray(value)
    if arr.size and arr.dtype.kind == "f" and np.any(arr != np.round(arr)):
        raise ValueError(f"input '{port}': particle indices must be whole numbers")
    if arr.size and arr.dtype.kind not in "iuf":
        raise ValueError(f"input '{port}': expected particle indices, got {arr.dtype} values")
    arr = arr.astype(np.int64).reshape(-1) if arr.size else np.zeros(0, np.int64)
    if n is not None and arr.size and (arr.min() < 0 or arr.max() >= n):
        bad = int(arr[(arr < 0) | (arr >= n)][0])
        raise ValueError(f"input '{port}': particle {bad} does not exist (there are {n})")
    return arr


def pairs(value: Any, port: str = "pairs") -> np.ndarray:
    arr = np.asarray(value)
    if arr.size == 0:
        return np.zeros((0, 2), np.int64)
    if arr.ndim == 1 and arr.size == 2:
        arr = arr.reshape(1, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"input '{port}': expected a (k, 2) array of particle index pairs, got shape {arr.shape}")
    if arr.dtype.kind not in "iuf" or (arr.dtype.kind == "f" and np.any(arr != np.round(arr))):
        raise ValueError(f"input '{port}': particle indices must be whole numbers")
    return arr.astype(np.int64)


def rest_lengths(rest: Any, pairs: np.ndarray, x: np.ndarray | None, prestrain: float, port: str = "rest_length") -> np.ndarray:
    """Rest lengths: given values, NaN -> current length / (1 + prestrain)."""
    k = len(pairs)
    r = np.asarray(rest, dtype=float)
    r = np.full(k, float(r)) if r.ndim == 0 else r.reshape(-1)
    if r.shape != (k,):
        raise ValueError(f"input '{port}': expected one value or {k} (one per pair), got {r.size}")
    missing = np.isnan(r)
    if missing.any():
        if x is None:
            raise ValueError(f"input '{port}': not given, and there are no 'points' to measure the current lengths")
        if prestrain <= -1:
            raise ValueError(f"input 'prestrain': must be > -1, got {prestrain}")
        check_range(pairs, len(x), "pairs")
        L = np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1)
        r = np.where(missing, L / (1.0 + prestrain), r)
    return r


def check_range(idx: np.ndarray, n: int, port: str) -> None:
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        bad = int(idx[(idx < 0) | (idx >= n)].reshape(-1)[0])
        raise ValueError(f"input '{port}': particle {bad} does not exist (the points have {n})")


GOAL_OUTPUT = Output(type=Goal, doc="the goal batch; wire into solver.relax goals")
POINTS_INPUT = Input(None, type=np.ndarray, access="list", doc="particle positions, N x 3 (for rest lengths and targets)")


def anchor_targets(idx: np.ndarray, points: Any, targets: Any) -> Any:
    """The given targets, else the anchored particles' own positions (None: the solver's)."""
    if targets is not None and len(targets):
        return targets
    if points is None:
        return None
    x = positions(points)
    check_range(idx, len(x), "indices")
    return x[idx]
