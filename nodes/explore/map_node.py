"""The ``explore.map`` node: the live time series, tick by tick, into an occupancy map and a configuration map.

Each tick it gets the sensor's pose (``origin`` and unit ``direction`` in the base frame: the end
effector's, from the physics forward model of the measured motor positions), the IR ``distance``,
the ``temperature``, the ``stiffness`` state, the configuration (``yaw``, ``pitch``) and whether
the robot is in ``contact``.  It appends a row to the time series (:mod:`.series`) and, when the
reading is usable, adds the ray to the 3D occupancy grid (:mod:`.occupancy`) and the visit to the
configuration map of that stiffness state (:mod:`.configmap`)::

    fk:    {type: kinematics.forward, in: {robot: robot.robot, dL: winders.dL_actual}}
    axis:  {type: core.expression, params: {expr: "[f[0][2], f[1][2], f[2][2]]"}, in: {f: fk.frame}}
    map:
      type: explore.map
      params: {path: out/exploration, voxel: 0.01, save_every: 500}
      in: {origin: fk.position, direction: axis.result, distance: sensor.distance,
           temperature: sensor.temperature, stale: sensor.stale, stiffness: state.value,
           yaw: fk.alpha, pitch: fk.beta, contact: touch.result}

What a tick does:

* ``record`` false: nothing (no row).
* A **stale** reading (``stale`` true) or **no reading** (``distance`` nan, or a non-finite
  pose): a row in the series, marked unused, and nothing else.
* Otherwise the ray goes into the grid (distance 0 is out of range: free out to
  ``max_range``; below ``min_range`` the reading is not trusted and the grid is left alone), the
  hit voxel's maximum temperature is kept if ``temperature_grid``, and the configuration (if
  yaw and pitch are numbers within the map's range) is counted as a visit with or without
  contact at this stiffness state.

Files (``path`` is a stem, relative to the graph file): ``PATH.npz`` the whole state
(:mod:`.store`), ``PATH.ply`` and ``PATH.glb`` the occupied voxels (:mod:`.cloud`),
``PATH.png`` the figure (:mod:`.figure`; more ``formats`` if asked).  They are written every
``save_every`` recorded ticks and at close (if anything was recorded since the last save), never
per tick; with ``resume`` the state is read back at setup and the exploration goes on from it
(rows, clock, counts and log-odds continue as if never stopped).

Timing (one ray per tick on the default 120 x 120 x 100 grid of 1 cm voxels, measured on a
shared two-core machine, so an upper bound): :meth:`~.occupancy.OccupancyGrid.integrate` about
1 ms for one ray (numpy's per-call overhead; 1.4 ms for 10 rays, 5 ms for 100, 40 ms for 1000),
0.8 ms to copy the log-odds for ``occupancy``, and the whole node's tick 3 ms (median): well
inside the live loop's 20 ms.  ``occupancy`` is an :class:`~.occupancy.OccupancyView` rather
than a bare array because the engine compares a new array with the previous one to detect a
change, which for 1.4 million voxels takes some 20 ms; a view compares by identity.  A save
writes the state in some 20 ms (100,000 voxels seen, 3,000 rows), but the PLY, GLB and figure take 1-2 s (a 3D render): a live
loop sets ``background: true`` to draw them in a worker process.
"""
from __future__ import annotations

import copy
import functools
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from flowgraph.node import Input, Node, Output, Param

from ..plot.background import ProcessWriter
from ..plot.output import brief, check_formats, resolve_path, save_figure
from .configmap import ConfigurationMap, state_label
from .occupancy import DEFAULT_CLAMP, DEFAULT_L_FREE, DEFAULT_L_OCC, OccupancyGrid, OccupancyView
from .series import TimeSeries
from .store import MapState, load_map, save_map

__all__ = ["ExploreMap", "write_products"]


def write_products(settings: tuple, job: tuple) -> list[str]:
    """The PLY, GLB and figure of one save (module level: a worker process runs it with ``background``)."""
    from .cloud import height_colours, height_range, write_glb, write_ply
    from .figure import exploration_figure

    stem, formats, title, voxel, bounds, base_radius = settings
    centres, probability, temperature, configurations, path, rows = job
    lo, hi = height_range(centres[:, 2], voxel)
    colours = height_colours(centres[:, 2], (lo, hi))
    comment = (f"flowgraph explore.map: {len(centres)} occupied voxels of {voxel:g} m, {rows} samples\n"
               f"colour: viridis by height z from {lo:.4g} m to {hi:.4g} m")
    files = [write_ply(f"{stem}.ply", centres, colours, probability, temperature, comment=comment)]
    glb = write_glb(f"{stem}.glb", centres, colours, voxel)
    if glb is not None:
        files.append(glb)
    fig = exploration_figure(centres, voxel=voxel, bounds=bounds, configurations=configurations, path=path,
                             base_radius=base_radius, title=title or None)
    files += save_figure(fig, Path(stem), formats)
    return files


class ExploreMap(Node):
    """Accumulate the live time series into a 3D occupancy map and per-stiffness configuration maps.

    Each tick: a row of the series; when the reading is usable, the ray into the occupancy grid
    (log-odds; free along the ray, occupied at its hit) and the configuration (yaw, pitch) into
    the configuration map of the stiffness state: reachable, blocked by contact, or unexplored.
    Writes PATH.npz (the state, to resume from), PATH.ply and PATH.glb (occupied voxels) and
    PATH.png (the figure) every save_every recorded ticks and at close.
    """

    type_name = "explore.map"
    path = Param("", type=str, doc="file stem of PATH.npz, .ply, .glb, .png (relative to the graph file); '': no files")
    voxel = Param(0.01, type=float, unit="m", doc="voxel edge")
    bounds = Param([[-0.6, -0.6, 0.0], [0.6, 0.6, 1.0]], type=list[list[float]], unit="m",
                   doc="[[x0, y0, z0], [x1, y1, z1]]: the mapped box in the base frame")
    max_range = Param(0.8, type=float, unit="m", doc="the sensor's range: a miss (distance 0) is free out to here")
    min_range = Param(0.1, type=float, unit="m", doc="readings closer than this are not trusted (no grid update)")
    l_occ = Param(DEFAULT_L_OCC, type=float, doc="log-odds added at a hit (0.85: p = 0.7)")
    l_free = Param(DEFAULT_L_FREE, type=float, doc="log-odds added along a ray before its hit (-0.4: p = 0.4)")
    clamp = Param(list(DEFAULT_CLAMP), type=list[float], doc="[l_min, l_max]: log-odds kept within (p 0.12 .. 0.97)")
    yaw_range = Param([-90.0, 90.0], type=list[float], unit="deg", doc="configuration map: yaw alpha from, to")
    pitch_range = Param([-90.0, 90.0], type=list[float], unit="deg", doc="configuration map: pitch beta from, to")
    bin = Param(5.0, type=float, unit="deg", doc="configuration map: bin size (yaw and pitch)")
    blocked_fraction = Param(0.0, type=float,
                             doc="a bin with contact is blocked when contacts / visits exceeds this "
                                 "(0: any contact blocks; 0.5: the majority decides)")
    temperature_grid = Param(False, type=bool, doc="keep each voxel's highest temperature at a hit (warm targets)")
    save_every = Param(0, type=int, doc="write the files every this many recorded ticks (0: only at close)")
    resume = Param(False, type=bool, doc="at setup, continue the exploration in PATH.npz if it exists")
    formats = Param(["png"], type=list[str], doc="figure formats, one file each")
    title = Param("", type=str, doc="figure title")
    base_radius = Param(0.06, type=float, unit="m", doc="radius of the robot's base drawn in the figure")
    background = Param(False, type=bool, doc="write the PLY, GLB and figure in a worker process (a live loop wants it)")

    origin = Input(type="array", access="list", unit="m", doc="the sensor's position (3), base frame")
    direction = Input(type="array", access="list", doc="the sensor's unit direction (3), base frame")
    distance = Input(type=float, unit="m", doc="IR distance (0: out of range, nan: no reading)")
    temperature = Input(math.nan, type=float, unit="degC", doc="temperature reading")
    stiffness = Input("default", doc="stiffness state: a label ('high', 'low') or a pretension (a number)")
    yaw = Input(math.nan, type=float, unit="deg", doc="configuration: yaw alpha (nan: not recorded)")
    pitch = Input(math.nan, type=float, unit="deg", doc="configuration: pitch beta (nan: not recorded)")
    contact = Input(False, type=bool, doc="the robot touches something in this configuration")
    stale = Input(False, type=bool, doc="the reading is stale (sensor.in's stale): only a series row")
    record = Input(True, type=bool, doc="false: skip this tick (no row)")

    occupancy = Output(type=OccupancyView, doc="the log-odds grid: .logodds float32 (x, y, z), 0 unknown, > 0 occupied; "
                                               ".lower, .voxel; np.asarray(...) is the array")
    occupied = Output(type="array", unit="m", doc="K x 3 centres of the occupied voxels (p > 0.5)")
    free_count = Output(type=int, doc="voxels with p < 0.5")
    occupied_count = Output(type=int, doc="voxels with p > 0.5")
    configurations = Output(type=dict, doc="stiffness state -> yaw x pitch int array: 0 unexplored, 1 reachable, 2 blocked")
    rows = Output(type=int, doc="rows in the time series")
    files = Output(type=list[str], doc="absolute paths written at the latest save")
    summary = Output(type=str, doc="one line: rows, voxels, configurations per state")

    # -- life cycle ------------------------------------------------------------------------------
    def setup(self) -> None:
        p = self.params
        if not (math.isfinite(p["max_range"]) and p["max_range"] > 0):
            raise ValueError(f"param 'max_range': expected a positive distance in metres, got {p['max_range']}")
        if not (math.isfinite(p["min_range"]) and 0 <= p["min_range"] < p["max_range"]):
            raise ValueError(f"param 'min_range': expected 0 <= min_range < max_range = {p['max_range']:g}, "
                             f"got {p['min_range']}")
        if p["save_every"] < 0:
            raise ValueError(f"param 'save_every': expected a number of ticks >= 0, got {p['save_every']}")
        if not p["base_radius"] >= 0:
            raise ValueError(f"param 'base_radius': expected >= 0 m, got {p['base_radius']}")
        bounds = p["bounds"]
        if len(bounds) != 2 or any(len(c) != 3 for c in bounds):
            raise ValueError(f"param 'bounds': expected [[x0, y0, z0], [x1, y1, z1]], got {bounds!r}")
        grid = _param_errors(lambda: OccupancyGrid(bounds[0], bounds[1], p["voxel"], l_occ=p["l_occ"],
                                                   l_free=p["l_free"], clamp=p["clamp"]))
        configs = _param_errors(lambda: ConfigurationMap(p["yaw_range"], p["pitch_range"], p["bin"],
                                                         p["blocked_fraction"]))
        self._formats = check_formats(p["formats"])
        self._stem = resolve_path(self.base_dir, _strip_suffix(p["path"])) if p["path"] else ""
        self._state_file = f"{self._stem}.npz" if self._stem else ""
        temperature = np.full(grid.shape, np.nan, dtype=np.float32) if p["temperature_grid"] else None
        self.state = MapState(grid, configs, TimeSeries(), temperature)
        if self._state_file and os.path.exists(self._state_file):
            if p["resume"]:
                try:
                    self.state = load_map(self._state_file, grid, configs, temperature=p["temperature_grid"])
                except ValueError as exc:
                    raise ValueError(f"param 'resume': {exc}") from None
            else:
                self.warn(f"{self._state_file} exists and is replaced at the first save (resume: false)")
        elif p["resume"] and not self._stem:
            raise ValueError("param 'resume': needs a 'path' to resume from")
        self._pending_dt = 0.0
        self._unsaved = 0                 # rows since the last save
        self._files: list[str] = []
        self._writer: ProcessWriter | None = None
        if p["background"] and self._stem:
            settings = self._product_settings()
            self._writer = ProcessWriter(functools.partial(write_products, settings), f"explore.map {self.id}")
        self._published: dict[str, Any] = {}
        self._versions: dict[str, Any] = {}

    def tick(self, dt: float) -> bool:
        self._pending_dt += dt
        return True                       # a row every tick, even when the inputs did not change

    def compute(self, origin: Any, direction: Any, distance: Any, temperature: Any, stiffness: Any,
                yaw: Any, pitch: Any, contact: Any, stale: Any, record: Any) -> dict[str, Any]:
        self._report_background()
        st = self.state
        st.clock += self._pending_dt
        self._pending_dt = 0.0
        if not record:
            return self._outputs()
        o = _vector(origin, "origin")
        d = _vector(direction, "direction")
        dist = _number(distance, "distance")
        if dist < 0:
            raise ValueError(f"input 'distance': expected a distance >= 0 m (0: out of range, nan: no reading), got {dist:g}")
        temp = _number(temperature, "temperature")
        a, b = _number(yaw, "yaw"), _number(pitch, "pitch")
        try:
            label = state_label(stiffness)
        except ValueError as exc:
            raise ValueError(f"input 'stiffness': {exc}") from None
        pose_ok = bool(np.isfinite(o).all() and np.isfinite(d).all())
        if pose_ok:
            norm = float(np.linalg.norm(d))
            if abs(norm - 1.0) > 0.01:
                raise ValueError(f"input 'direction': expected a unit vector, got {brief(d.tolist())} of length {norm:.4g}")
            d = d / norm
        used = bool(pose_ok and not stale and not math.isnan(dist))
        st.series.append(st.clock, o, d, dist, temp, label, a, b, bool(contact), used)
        st.ticks += 1
        if used:
            hits = st.grid.integrate(o, d, dist, self.params["max_range"], self.params["min_range"])
            if st.temperature is not None and hits[0] >= 0 and math.isfinite(temp):
                flat = st.temperature.reshape(-1)
                flat[hits[0]] = np.fmax(flat[hits[0]], temp)
            st.configurations.add(label, a, b, bool(contact))
        self._unsaved += 1
        every = self.params["save_every"]
        if every and self._stem and self._unsaved >= every:
            self._save()
        return self._outputs()

    def close(self) -> None:
        if getattr(self, "_unsaved", 0) and self._stem:   # setup may have failed
            self._save()
        if getattr(self, "_writer", None) is not None:
            self._writer.close()           # the last files are on disk when the graph stops
            self._report_background()

    def studio_info(self) -> dict[str, Any]:
        """Counts for ``flowgraph studio``: rows, occupied and free voxels, states seen."""
        st = getattr(self, "state", None)
        if st is None:
            return {}
        return {"rows": len(st.series), "occupied": st.grid.occupied_count, "free": st.grid.free_count,
                "states": st.configurations.labels}

    # -- outputs ---------------------------------------------------------------------------------
    def _outputs(self) -> dict[str, Any]:
        st, pub, seen = self.state, self._published, self._versions
        grid = st.grid
        if seen.get("grid") != grid.version:
            pub["occupancy"] = grid.view()
            seen["grid"] = grid.version
        pub["occupied"] = grid.occupied()            # cached by the grid until its occupied set changes
        cfg = st.configurations
        versions = dict(cfg.version)
        if seen.get("configurations") != versions:
            old = pub.get("configurations", {})
            maps = {}
            for label in cfg.labels:
                if label in old and seen.get("configurations", {}).get(label) == versions[label]:
                    maps[label] = old[label]
                else:
                    m = cfg.states(label).astype(int)
                    m.flags.writeable = False
                    maps[label] = m
            pub["configurations"] = maps
            seen["configurations"] = versions
        return {"occupancy": pub["occupancy"], "occupied": pub["occupied"], "free_count": grid.free_count,
                "occupied_count": grid.occupied_count, "configurations": pub["configurations"],
                "rows": len(st.series), "files": list(self._files), "summary": self._summary()}

    def _summary(self) -> str:
        st = self.state
        g = st.grid
        parts = [f"{len(st.series)} rows ({st.series.used} used)",
                 f"{g.occupied_count} occupied, {g.free_count} free of {g.logodds.size} voxels ({g.voxel * 1000:g} mm)"]
        for label, c in st.configurations.summary().items():
            parts.append(f"{label}: {c['reachable']} reachable, {c['blocked']} blocked")
        return "; ".join(parts)

    # -- files -----------------------------------------------------------------------------------
    def _product_settings(self) -> tuple:
        p = self.params
        return (self._stem, self._formats, p["title"], float(p["voxel"]), [list(c) for c in p["bounds"]],
                float(p["base_radius"]))

    def _save(self) -> None:
        st = self.state
        written = [save_map(self._state_file, st)]
        self._unsaved = 0
        index = st.grid.occupied_index()
        centres = st.grid.centres(index)
        probability = 1.0 / (1.0 + np.exp(-st.grid.logodds.reshape(-1)[index].astype(float)))
        temperature = st.temperature.reshape(-1)[index].copy() if st.temperature is not None else None
        job = (centres, probability, temperature, copy.deepcopy(st.configurations), st.series.path(), len(st.series))
        if self._writer is not None:
            self._files = written + self._files[1:]     # the products follow when the worker is done
            self._writer.submit(job)
        else:
            self._files = written + write_products(self._product_settings(), job)

    def _report_background(self) -> None:
        """The worker's results, warnings and failure since the last call, as this node's own."""
        if self._writer is None:
            return
        done = self._writer.collect(self.warn, f"{self._stem}.ply/.glb/.png")
        if done:
            self._files = self._files[:1] + done[-1]


def _param_errors(make: Any) -> Any:
    """Build a map; its ValueErrors start with the param's name: say that it is a param."""
    try:
        return make()
    except ValueError as exc:
        name, _, rest = str(exc).partition(":")
        raise ValueError(f"param {name!r}:{rest}") from None


def _strip_suffix(path: str) -> str:
    """'out/map.npz' -> 'out/map' (any of the node's suffixes); 'out/map' stays."""
    head, suffix = os.path.splitext(path)
    return head if suffix.lower() in (".npz", ".ply", ".glb", ".png", ".svg", ".pdf") else path


def _vector(value: Any, port: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"input {port!r}: expected 3 numbers (x, y, z), got {brief(value)}") from None
    if v.size != 3 or v.ndim > 2:
        raise ValueError(f"input {port!r}: expected 3 numbers (x, y, z), got shape {v.shape}: {brief(value)}")
    return v.reshape(3)


def _number(value: Any, port: str) -> float:
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"input {port!r}: expected a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"input {port!r}: expected a number, got {brief(value)}") from None
