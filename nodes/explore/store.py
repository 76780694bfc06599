"""The map file: everything an exploration has learnt, in one ``.npz``, so that a later run resumes it.

One file holds the occupancy grid (sparse: only the voxels seen), the configuration map of every
stiffness state, the time series, the optional per-voxel maximum temperature, and the node's
clock and tick count, each under a prefix (``occupancy.index``, ``configurations.counts``,
``series.values``, ...), beside a ``kind`` marker and a format ``version``.  No pickles: the
file is read with ``allow_pickle=False``.

Writes are atomic (:func:`atomic_write`: a hidden temporary file in the same folder, renamed over
the old one), so a crash during a save leaves the previous map intact.  :func:`load_map` checks
that the file is a map file and that its grid (voxel, bounds) and configuration bins are the
ones asked for; the errors name the file.

>>> import os, tempfile
>>> from .occupancy import OccupancyGrid
>>> from .configmap import ConfigurationMap
>>> from .series import TimeSeries
>>> state = MapState(OccupancyGrid([0, 0, 0], [1, 1, 1], 0.1), ConfigurationMap(), TimeSeries())
>>> with tempfile.TemporaryDirectory() as folder:
...     path = os.path.join(folder, "map.npz")
...     save_map(path, state)
...     again = load_map(path, OccupancyGrid([0, 0, 0], [1, 1, 1], 0.1), ConfigurationMap())
...     load_map(path, OccupancyGrid([0, 0, 0], [1, 1, 1], 0.05), ConfigurationMap())
Traceback (most recent call last):
...
ValueError: .../map.npz holds a map of voxel 0.1 m over bounds [[0, 0, 0], [1, 1, 1]], not voxel 0.05 m over bounds [[0, 0, 0], [1, 1, 1]]: use the same voxel and bounds, or another path
"""
from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass, field
from typing import Any, Callable, IO

import numpy as np

from flowgraph.atomic import atomic_path

from .configmap import ConfigurationMap
from .occupancy import OccupancyGrid
from .series import TimeSeries

__all__ = ["MapState", "save_map", "load_map", "atomic_write", "KIND", "VERSION"]

KIND = "flowgraph explore.map"
VERSION = 1


@dataclass
class MapState:
    """An exploration in memory: the maps, the series, and the node's clock and tick count."""

    grid: OccupancyGrid
    configurations: ConfigurationMap
    series: TimeSeries
    temperature: np.ndarray | None = None    # max temperature per voxel (nan: none), the grid's shape
    clock: float = 0.0
    ticks: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


def atomic_write(path: str, write: Callable[[IO[bytes]], None]) -> str:
    """Call ``write(fh)`` on a hidden temporary file beside ``path``, then rename it over ``path``.

    The folder is created.  If ``write`` fails, ``path`` is as it was and no temporary file remains.
    Returns the absolute path.
    """
    target = os.path.abspath(path)
    with atomic_path(target) as tmp, open(tmp, "wb") as fh:
        write(fh)
    return target


def save_map(path: str, state: MapState) -> str:
    """Write the whole state to ``path`` (an ``.npz``), atomically; return the absolute path."""
    arrays: dict[str, Any] = {"kind": np.array(KIND), "version": np.array(VERSION),
                              "clock": np.array(float(state.clock)), "ticks": np.array(int(state.ticks))}
    arrays.update({f"occupancy.{k}": v for k, v in state.grid.to_arrays().items()})
    arrays.update({f"configurations.{k}": v for k, v in state.configurations.to_arrays().items()})
    arrays.update({f"series.{k}": v for k, v in state.series.to_arrays().items()})
    if state.temperature is not None:
        flat = state.temperature.reshape(-1)
        seen = np.flatnonzero(np.isfinite(flat))
        arrays["temperature.index"] = seen
        arrays["temperature.value"] = flat[seen].astype(np.float32)
    return atomic_write(path, lambda fh: np.savez(fh, **arrays))


def load_map(path: str, grid: OccupancyGrid, configurations: ConfigurationMap, *,
             temperature: bool = False) -> MapState:
    """Read a map file written by :func:`save_map` for a node with this grid and these bins.

    ``grid`` and ``configurations`` are the (empty) maps the node would start with: the file must
    have the same voxel and bounds and the same bins; its log-odds are taken with ``grid``'s
    sensor model (l_occ, l_free, clamp) and its bins with ``configurations``' blocked fraction.

    Raises
    ------
    ValueError
        The file is not a map file, is of a newer format, is damaged, or holds another grid or
        other bins (each message names the file).
    """
    where = os.path.abspath(path)
    try:
        if not zipfile.is_zipfile(where):                 # an .npz is a zip archive of .npy files
            raise ValueError("not an .npz archive")
        with np.load(where, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{where} is not an explore.map file (it cannot be read as .npz: {exc})") from None
    if str(arrays.get("kind", "")) != KIND:
        raise ValueError(f"{where} is not an explore.map file (no kind marker {KIND!r}; "
                         f"it holds {', '.join(sorted(arrays)) or 'nothing'})")
    version = int(arrays.get("version", 0))
    if version > VERSION:
        raise ValueError(f"{where} is an explore.map file of format {version}, newer than this version reads ({VERSION})")

    def part(prefix: str) -> dict[str, Any]:
        return {k[len(prefix) + 1:]: v for k, v in arrays.items() if k.startswith(prefix + ".")}

    try:
        stored_grid = OccupancyGrid.from_arrays(part("occupancy"), l_occ=grid.l_occ, l_free=grid.l_free,
                                                clamp=(grid.l_min, grid.l_max))
    except (KeyError, ValueError) as exc:
        raise ValueError(f"{where} is a damaged explore.map file (occupancy: {exc})") from None
    if not stored_grid.same_geometry(grid):
        raise ValueError(f"{where} holds a map of {_geometry(stored_grid)}, not {_geometry(grid)}: "
                         "use the same voxel and bounds, or another path")
    try:
        stored_cfg = ConfigurationMap.from_arrays(part("configurations"), configurations.blocked_fraction)
    except (KeyError, ValueError) as exc:
        raise ValueError(f"{where} is a damaged explore.map file (configurations: {exc})") from None
    if not stored_cfg.same_grid(configurations):
        raise ValueError(f"{where} holds configurations over {_bins(stored_cfg)}, not {_bins(configurations)}: "
                         "use the same yaw_range, pitch_range and bin, or another path")
    try:
        series = TimeSeries.from_arrays(part("series"))
    except (KeyError, ValueError) as exc:
        raise ValueError(f"{where} is a damaged explore.map file (series: {exc})") from None
    temp = None
    if temperature:
        temp = np.full(grid.shape, np.nan, dtype=np.float32)
        if "temperature.index" in arrays:
            index = np.asarray(arrays["temperature.index"], dtype=np.int64)
            values = np.asarray(arrays["temperature.value"], dtype=np.float32)
            if index.size != values.size or (index.size and (index.min() < 0 or index.max() >= temp.size)):
                raise ValueError(f"{where} is a damaged explore.map file (temperature: the voxels do not fit the grid)")
            temp.reshape(-1)[index] = values
    return MapState(stored_grid, stored_cfg, series, temp, clock=float(arrays.get("clock", series.last_time)),
                    ticks=int(arrays.get("ticks", len(series))))


def _number(x: float) -> str:
    return format(float(x), "g")


def _geometry(g: OccupancyGrid) -> str:
    lo = ", ".join(map(_number, g.lower))
    hi = ", ".join(map(_number, g.requested_upper))
    return f"voxel {_number(g.voxel)} m over bounds [[{lo}], [{hi}]]"


def _bins(m: ConfigurationMap) -> str:
    return (f"yaw [{_number(m.yaw_range[0])}, {_number(m.yaw_range[1])}] and pitch "
            f"[{_number(m.pitch_range[0])}, {_number(m.pitch_range[1])}] in bins of "
            f"{_number(m.yaw_bin)} x {_number(m.pitch_bin)} deg")
