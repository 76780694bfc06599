"""``trajectory.path`` and ``trajectory.deviation``: a desired trajectory in time, and how far the robot was from it.

A trajectory is yaw (alpha) and pitch (beta) in degrees as functions of time, the configuration
angles of the paper (its cable-strain figures and the authors' published ``yawAngByTime`` and
``pitchAngByTime`` runs use the same two).  :class:`Path` is the value: waypoints
(time, yaw, pitch) from a list or a CSV file with an interpolation between them, or a closed-form
shape (``circle``, ``figure8``, ``step``, ``sine``).  It answers, for any time, the desired yaw and
pitch, which lap of a repeating path it is in, the phase within that lap (0 at its start, 1 at its
end) and whether the path is done::

    >>> p = Path.shape("circle", amplitude=10.0, period=4.0, repeat=True)
    >>> s = p.at(5.0)                      # a quarter into the second lap
    >>> round(s.yaw, 6), round(s.pitch, 6), s.lap, s.phase, s.done
    (0.0, 10.0, 1, 0.25, False)

``trajectory.deviation`` records desired against actual tick by tick: the error now
(desired - actual), its RMS and maximum so far, the RMS of each lap of a repeating path, the
series as a dict of arrays, and a figure in the authors' form (angle in degrees by time, yaw and
pitch each desired against actual, the deviation by time below; :mod:`.trajectory_plot`) with a
CSV of the series, written at close, at lap ends and every ``every`` seconds of the series' time.

The figure and the CSV may be written in a worker process (``background: true``), so a live loop's
tick never waits for matplotlib; :func:`write_series_csv` and :func:`read_waypoints` work without
a graph.
"""
from __future__ import annotations

import csv
import functools
import math
import os
import re
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from flowgraph.atomic import atomic_path
from flowgraph.node import Input, Node, Output, Param

from ..plot.background import ProcessWriter
from ..plot.output import check_formats, planned_files, resolve_path

__all__ = ["Path", "PathSample", "PathNode", "Deviation", "SERIES_COLUMNS", "read_waypoints",
           "write_series_csv", "SHAPES", "INTERPOLATIONS"]

SHAPES = ("circle", "figure8", "step", "sine")
INTERPOLATIONS = ("linear", "cubic", "hold")

#: the series' columns, in the CSV's order (the command columns only when a command was given)
SERIES_COLUMNS = ("time", "lap", "desired_yaw", "desired_pitch", "actual_yaw", "actual_pitch",
                  "error_yaw", "error_pitch", "command_yaw", "command_pitch")

#: a time within this many laps of a lap boundary, a step's edge or a waypoint (hold) is on it: a timer
#: sums its ticks' dt, so 20 s of 0.05 s ticks may come to 19.999999999999996
_SNAP = 1e-9


# ------------------------------------------------------------------------------------------ the path
@dataclass(frozen=True)
class PathSample:
    """The path at one time: desired ``yaw`` and ``pitch`` (deg), ``lap`` (0, 1, ...), ``phase`` in
    [0, 1] within the lap, ``index`` (the last waypoint passed; 0 for a shape) and ``done`` (past the end)."""

    yaw: float
    pitch: float
    lap: int
    phase: float
    index: int
    done: bool


class Path:
    """A desired trajectory: yaw and pitch (deg) by time (s), from waypoints or a closed-form shape.

    Build one with :meth:`from_waypoints`, :meth:`from_csv` or :meth:`shape`; read it with
    :meth:`at` (one time) or :meth:`evaluate` (an array of times).  Immutable.

    A lap is the waypoints from the first time to the last (a shape: one ``period``).  Without
    ``repeat`` the path runs one lap; with it, ``laps`` laps (0: without end).  Before the first
    time the path holds its first point; past its end, its last point, with ``done`` true.
    """

    __slots__ = ("kind", "times", "values", "interpolation", "repeat", "laps", "amplitude", "period",
                 "center", "direction", "closed", "_spline")

    def __init__(self, kind: str, times: np.ndarray, values: np.ndarray, *, interpolation: str = "linear",
                 repeat: bool = False, laps: int = 0, amplitude: float = 0.0, period: float = 0.0,
                 center: tuple[float, float] = (0.0, 0.0), direction: float = 0.0):
        times = np.array(times, dtype=float)
        values = np.array(values, dtype=float).reshape(-1, 2)
        times.setflags(write=False)
        values.setflags(write=False)
        set_ = functools.partial(object.__setattr__, self)
        set_("kind", kind)
        set_("times", times)
        set_("values", values)
        set_("interpolation", interpolation)
        set_("repeat", bool(repeat))
        set_("laps", int(laps))
        set_("amplitude", float(amplitude))
        set_("period", float(period))
        set_("center", (float(center[0]), float(center[1])))
        set_("direction", float(direction))
        set_("closed", bool(len(values) > 1 and np.allclose(values[0], values[-1], rtol=0.0, atol=1e-9)))
        spline = None
        if kind == "waypoints" and interpolation == "cubic" and len(times) >= 2:
            from scipy.interpolate import CubicSpline   # only for cubic paths: scipy.interpolate costs an import

            periodic = self.repeat and self.closed and len(times) >= 3
            vals = values.copy()
            if periodic:
                vals[-1] = vals[0]                      # exactly, as CubicSpline's periodic condition asks
            spline = CubicSpline(times, vals, axis=0, bc_type="periodic" if periodic else "not-a-knot")
        set_("_spline", spline)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"a Path is immutable: cannot set {name!r}")

    def __repr__(self) -> str:
        laps = "" if not self.repeat else f", repeat, laps {self.laps or 'without end'}"
        if self.kind == "waypoints":
            return (f"Path({len(self.times)} waypoints over {self.duration:g} s, {self.interpolation}{laps})")
        return f"Path({self.kind}, amplitude {self.amplitude:g} deg, period {self.period:g} s{laps})"

    # -- construction ----------------------------------------------------------------------------
    @classmethod
    def from_waypoints(cls, times: Sequence[float], yaw: Sequence[float], pitch: Sequence[float], *,
                       interpolation: str = "linear", repeat: bool = False, laps: int = 0,
                       where: Callable[[int, int], str] | None = None) -> "Path":
        """A path through waypoints (time s, yaw deg, pitch deg), ``interpolation`` linear, cubic or hold.

        ``cubic`` is a cubic spline through the waypoints (periodic when the path repeats and ends
        where it starts, else not-a-knot); ``hold`` keeps each waypoint until the next one (steps).

        Raises
        ------
        ValueError
            No waypoints, a value that is not finite, times that do not increase strictly (the
            message names the row: ``where(row, column)``, by default ``waypoints[row]``), an
            unknown interpolation, or a repeating path of one waypoint.

        Examples
        --------
        >>> p = Path.from_waypoints([0, 1, 2], [0, 10, 0], [0, 0, 5])
        >>> p.at(0.5).yaw, p.at(1.5).pitch, p.at(3.0).done
        (5.0, 2.5, True)
        >>> Path.from_waypoints([0, 1, 1], [0, 1, 2], [0, 0, 0])
        Traceback (most recent call last):
        ...
        ValueError: waypoints[2]: time 1 is not after the previous row's 1 (times must increase strictly)
        """
        where = where or (lambda row, column: f"waypoints[{row}]")
        if interpolation not in INTERPOLATIONS:
            raise ValueError(f"interpolation must be one of {', '.join(INTERPOLATIONS)}, got {interpolation!r}")
        t = np.asarray(times, dtype=float).ravel()
        a = np.asarray(yaw, dtype=float).ravel()
        b = np.asarray(pitch, dtype=float).ravel()
        if not (t.size == a.size == b.size):
            raise ValueError(f"times, yaw and pitch differ in length ({t.size}, {a.size}, {b.size})")
        if t.size == 0:
            raise ValueError("a path needs at least one waypoint (time, yaw, pitch)")
        for column, (name, v) in enumerate((("time", t), ("yaw", a), ("pitch", b))):
            bad = np.flatnonzero(~np.isfinite(v))
            if bad.size:
                row = int(bad[0])
                raise ValueError(f"{where(row, column)}: {name} is {v[row]}, not a finite number")
        steps = np.flatnonzero(np.diff(t) <= 0)
        if steps.size:
            row = int(steps[0]) + 1
            raise ValueError(f"{where(row, 0)}: time {t[row]:g} is not after the previous row's {t[row - 1]:g} "
                             f"(times must increase strictly)")
        if repeat and t.size < 2:
            raise ValueError("a repeating path needs at least two waypoints (a lap is the first to the last)")
        _check_laps(laps)
        return cls("waypoints", t, np.column_stack([a, b]), interpolation=interpolation, repeat=repeat, laps=laps)

    @classmethod
    def from_csv(cls, path: str | os.PathLike[str], *, interpolation: str = "linear", repeat: bool = False,
                 laps: int = 0) -> "Path":
        """A path through the waypoints of a CSV file (:func:`read_waypoints`); errors name file, line and column."""
        times, yaw, pitch, where = read_waypoints(path)
        return cls.from_waypoints(times, yaw, pitch, interpolation=interpolation, repeat=repeat, laps=laps,
                                  where=where)

    @classmethod
    def shape(cls, name: str, *, amplitude: float, period: float, center: Sequence[float] = (0.0, 0.0),
              direction: float = 0.0, repeat: bool = False, laps: int = 0) -> "Path":
        """A closed-form path of phase p = time / period, ``amplitude`` A (deg) about ``center`` (yaw, pitch):

        * ``circle``: yaw = A cos(2 pi p), pitch = A sin(2 pi p) (counter-clockwise from +yaw);
        * ``figure8``: yaw = A sin(2 pi p), pitch = A/2 sin(4 pi p) (a lemniscate of Gerono);
        * ``sine``: s = A sin(2 pi p) along ``direction`` (deg from +yaw toward +pitch);
        * ``step``: s = A for the first half of each lap, 0 for the second, along ``direction``
          (the authors' step runs: a yaw step is direction 0, a pitch step 90).

        Raises
        ------
        ValueError
            An unknown shape, a period that is not > 0, a value that is not finite.

        Examples
        --------
        >>> p = Path.shape("step", amplitude=20.0, period=2.0, direction=90.0)
        >>> [(round(p.at(t).yaw, 9), p.at(t).pitch) for t in (0.5, 1.5)]
        [(0.0, 20.0), (0.0, 0.0)]
        """
        if name not in SHAPES:
            raise ValueError(f"shape must be one of {', '.join(SHAPES)}, got {name!r}")
        c = [float(v) for v in center]
        if len(c) != 2:
            raise ValueError(f"center must be [yaw, pitch] (deg), got {list(center)!r}")
        for what, v in (("amplitude", amplitude), ("direction", direction), ("center yaw", c[0]),
                        ("center pitch", c[1])):
            if not math.isfinite(float(v)):
                raise ValueError(f"{what} must be a finite number, got {v}")
        if not (math.isfinite(float(period)) and period > 0):
            raise ValueError(f"period must be > 0 (s), got {period}")
        _check_laps(laps)
        return cls(name, np.array([0.0, float(period)]), np.zeros((2, 2)), repeat=repeat, laps=laps,
                   amplitude=amplitude, period=period, center=(c[0], c[1]), direction=direction)

    # -- reading ---------------------------------------------------------------------------------
    @property
    def start(self) -> float:
        """The time of the first waypoint (a shape: 0)."""
        return float(self.times[0])

    @property
    def duration(self) -> float:
        """One lap's length (s): the first waypoint to the last, or a shape's period."""
        return float(self.times[-1] - self.times[0])

    def at(self, time: float) -> PathSample:
        """The path at one time (s)."""
        yaw, pitch, lap, phase, index, done = self.evaluate(np.array([float(time)]))
        return PathSample(float(yaw[0]), float(pitch[0]), int(lap[0]), float(phase[0]), int(index[0]), bool(done[0]))

    def evaluate(self, times: Any) -> tuple[np.ndarray, ...]:
        """yaw, pitch, lap, phase, index, done at an array of times (s), each an array of its shape.

        Raises
        ------
        ValueError
            A time that is not finite.
        """
        t = np.asarray(times, dtype=float)
        if not np.all(np.isfinite(t)):
            raise ValueError(f"time must be a finite number (s), got {t.ravel()[~np.isfinite(t.ravel())][0]}")
        T = self.duration
        if T <= 0.0:                                   # one waypoint: a point
            zeros = np.zeros(t.shape, dtype=int)
            return (np.full(t.shape, self.values[0, 0]), np.full(t.shape, self.values[0, 1]), zeros,
                    np.zeros(t.shape), zeros, t > self.start)
        total = math.inf if (self.repeat and self.laps == 0) else (self.laps if self.repeat else 1)
        u = (t - self.start) / T
        done = u > total * (1.0 + _SNAP) + _SNAP
        uc = np.clip(u, 0.0, total)
        lap = np.floor(uc + _SNAP)
        at_end = lap >= total
        lap = np.where(at_end, total - 1, lap)
        phase = np.where(at_end, 1.0, np.clip(uc - lap, 0.0, 1.0))
        # the time within the lap, from the time itself (not start + phase * T, which rounds off a waypoint)
        local = np.where(at_end, self.times[-1], np.clip(t - lap * T, self.start, self.times[-1]))
        yaw, pitch, index = self._lap_values(phase, local)
        return yaw, pitch, lap.astype(int), phase, index, done

    def _lap_values(self, phase: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """yaw, pitch and waypoint index at phases in [0, 1] of a lap (``s``: the waypoints' time there)."""
        if self.kind != "waypoints":
            return (*self._shape_values(phase), np.zeros(phase.shape, dtype=int))
        slack = _SNAP * self.duration           # a timer's summed ticks may round just below a waypoint
        index = np.clip(np.searchsorted(self.times, s + slack, side="right") - 1, 0, len(self.times) - 1)
        if self.interpolation == "hold":
            v = self.values[index]
            return v[..., 0], v[..., 1], index
        if self.interpolation == "cubic" and self._spline is not None:
            v = self._spline(s)
            return v[..., 0], v[..., 1], index
        return (np.interp(s, self.times, self.values[:, 0]), np.interp(s, self.times, self.values[:, 1]), index)

    def _shape_values(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        A, (cy, cp) = self.amplitude, self.center
        w = 2.0 * math.pi * p
        if self.kind == "circle":
            return cy + A * np.cos(w), cp + A * np.sin(w)
        if self.kind == "figure8":
            return cy + A * np.sin(w), cp + 0.5 * A * np.sin(2.0 * w)
        # the step's edge, like a lap's: a phase within _SNAP below it is on it (a timer's summed ticks)
        s = A * np.sin(w) if self.kind == "sine" else np.where(p < 0.5 - _SNAP, A, 0.0)
        d = math.radians(self.direction)
        return cy + s * math.cos(d), cp + s * math.sin(d)


def _check_laps(laps: Any) -> None:
    if isinstance(laps, bool) or not isinstance(laps, (int, np.integer)) or laps < 0:
        raise ValueError(f"laps must be a whole number >= 0 (0: without end), got {laps!r}")


# -------------------------------------------------------------------------------------- CSV waypoints
_TIME_NAMES = ("time", "t")
_YAW_NAMES = ("yaw", "alpha", "α", "a")
_PITCH_NAMES = ("pitch", "beta", "β", "b")
_UNIT = re.compile(r"\s*[\(\[].*[\)\]]\s*$")      # "time (s)", "yaw [deg]"


def read_waypoints(path: str | os.PathLike[str]) -> tuple[list[float], list[float], list[float],
                                                           Callable[[int, int], str]]:
    """The waypoints of a CSV file: times, yaws, pitches, and ``where(row, column)`` naming a cell.

    The file has a header naming its columns ``time`` (or ``t``), ``yaw`` (or ``alpha``, ``α``) and
    ``pitch`` (or ``beta``, ``β``), in any order, case and with a unit in brackets
    (``time (s)``); other columns are ignored.  A UTF-8 byte-order mark, blank lines and lines
    starting with ``#`` are skipped.  Each data row gives a time (s), a yaw and a pitch (deg).

    Raises
    ------
    FileNotFoundError
        There is no such file (the message names it).
    ValueError
        ``FILE:LINE:COLUMN: column K (name): message`` (LINE and COLUMN count from 1, COLUMN in
        characters as an editor shows it, K the CSV column) for a cell that is missing or not a
        number; ``FILE:LINE:COLUMN: ...`` for a header without one of the columns; the times' order
        and finiteness are checked by :meth:`Path.from_waypoints` with the same naming.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     name = os.path.join(folder, "p.csv")
    ...     with open(name, "w") as fh:
    ...         _ = fh.write("time (s),yaw,pitch\\n0,0,0\\n1,ten,0\\n")
    ...     try:
    ...         read_waypoints(name)
    ...     except ValueError as exc:
    ...         print(str(exc).replace(name, "p.csv"))
    p.csv:3:3: column 2 (yaw): 'ten' is not a number
    """
    name = os.fspath(path)
    if not os.path.exists(name):
        raise FileNotFoundError(f"trajectory file not found: {name}")
    if os.path.isdir(name):
        raise ValueError(f"{name}: is a folder, not a CSV file")
    try:
        with open(name, newline="", encoding="utf-8-sig") as fh:
            text = fh.read()
    except UnicodeDecodeError as exc:
        raise ValueError(f"{name}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    columns: tuple[int, int, int] | None = None
    header: list[str] = []
    values: tuple[list[float], list[float], list[float]] = ([], [], [])
    cells: list[list[tuple[int, int]]] = []          # per data row, (line, character column) of each used cell
    for line_no, raw in enumerate(text.splitlines(), start=1):
        if not raw.strip() or raw.lstrip().startswith("#"):
            continue
        try:
            row = next(csv.reader([raw], strict=True))
        except csv.Error as exc:
            raise ValueError(f"{name}:{line_no}:1: {exc}") from None
        starts = _field_starts(raw)
        if columns is None:
            header = [c.strip() for c in row]
            columns = _header_columns(header, name, line_no)
            continue
        found = []
        for axis, k in enumerate(columns):
            col = starts[k] + 1 if k < len(starts) else len(raw) + 1
            label = f"{name}:{line_no}:{col}: column {k + 1} ({header[k]})"
            cell = row[k].strip() if k < len(row) else ""
            if not cell:
                raise ValueError(f"{label}: missing value (the row has {len(row)} column{'s' * (len(row) != 1)})")
            try:
                v = float(cell)
            except ValueError:
                raise ValueError(f"{label}: {cell!r} is not a number") from None
            values[axis].append(v)
            found.append((line_no, col))
        cells.append(found)
    if columns is None:
        raise ValueError(f"{name}: empty; expected a header (time, yaw, pitch) and rows of numbers")
    if not cells:
        raise ValueError(f"{name}: a header but no waypoints")

    def where(row: int, column: int) -> str:
        line, col = cells[row][column]
        k = columns[column]
        return f"{name}:{line}:{col}: column {k + 1} ({header[k]})"

    return values[0], values[1], values[2], where


def _header_columns(header: list[str], name: str, line: int) -> tuple[int, int, int]:
    keys = [_UNIT.sub("", h).strip().lower() for h in header]
    out = []
    for what, names in (("time", _TIME_NAMES), ("yaw", _YAW_NAMES), ("pitch", _PITCH_NAMES)):
        hits = [k for k, h in enumerate(keys) if h in names]
        if not hits:
            raise ValueError(f"{name}:{line}:1: the header [{', '.join(header)}] has no {what} column "
                             f"(expected one named {' or '.join(repr(n) for n in names[:3])})")
        if len(hits) > 1:
            raise ValueError(f"{name}:{line}:1: the header [{', '.join(header)}] has {len(hits)} {what} columns "
                             f"({', '.join(repr(header[k]) for k in hits)})")
        out.append(hits[0])
    return out[0], out[1], out[2]


def _field_starts(line: str) -> list[int]:
    """The character offset where each CSV field of one line starts (commas inside quotes do not split)."""
    starts, quoted = [0], False
    for i, ch in enumerate(line):
        if ch == '"':
            quoted = not quoted
        elif ch == "," and not quoted:
            starts.append(i + 1)
    return starts


# ------------------------------------------------------------------------------------ trajectory.path
class PathNode(Node):
    """A desired trajectory: yaw and pitch (deg) at the input ``time`` (s), from waypoints, a CSV file or a shape.

    Give exactly one of ``waypoints`` (a list of [time, yaw, pitch]), ``file`` (a CSV with the
    columns time, yaw, pitch; relative to the graph file) or ``shape`` (circle, figure8, step,
    sine, with ``amplitude``, ``period``, ``center``, ``direction``).  Waypoints are joined by
    ``interpolation`` (linear, cubic spline, or hold: steps).  One lap runs from the first waypoint
    to the last (a shape: one period); ``repeat`` runs ``laps`` of them (0: without end), and
    ``lap`` and ``phase`` say where in them the time is (for ``control.correct``'s learning and
    ``trajectory.deviation``'s per-lap RMS).  Before the start the path holds its first point;
    past its end its last, with ``done`` true.  Times must increase strictly and values be
    finite: an error names the row (a file's: file, line and column).
    """

    type_name = "trajectory.path"
    waypoints = Param([], type=list[list[float]], doc="[[time s, yaw deg, pitch deg], ...], times increasing")
    file = Param("", type=str, doc="CSV of waypoints: a header with time, yaw, pitch (relative to the graph file)")
    shape = Param("", type=str, choices=("",) + SHAPES, doc="a closed-form path instead: circle, figure8, step, sine")
    amplitude = Param(10.0, type=float, unit="deg", doc="shape: its size (circle: radius)")
    period = Param(4.0, type=float, unit="s", doc="shape: the length of one lap")
    center = Param([0.0, 0.0], type=list[float], unit="deg", doc="shape: [yaw, pitch] it is drawn about")
    direction = Param(0.0, type=float, unit="deg", doc="step and sine: the line they move on, from +yaw toward +pitch")
    interpolation = Param("linear", type=str, choices=INTERPOLATIONS,
                          doc="between waypoints: linear, cubic (spline), hold (each until the next)")
    repeat = Param(False, type=bool, doc="run the path again and again (see laps); else once, then done")
    laps = Param(0, type=int, doc="repeat: how many laps (0: without end)")

    time = Input(type=float, unit="s", doc="the time on the path (core.timer's elapsed)")

    yaw = Output(type=float, unit="deg", doc="desired yaw (alpha)")
    pitch = Output(type=float, unit="deg", doc="desired pitch (beta)")
    done = Output(type=bool, doc="the time is past the path's end (never, repeating without end)")
    lap = Output(type=int, doc="the lap the time is in: 0, 1, ...")
    phase = Output(type=float, doc="where in its lap: 0 at the start, 1 at the end")
    index = Output(type=int, doc="the last waypoint passed (0-based; 0 for a shape)")
    duration = Output(type=float, unit="s", doc="one lap's length")

    def setup(self) -> None:
        p = self.params
        given = [k for k in ("waypoints", "file", "shape") if p.get(k)]
        if len(given) != 1:
            which = " and ".join(f"'{k}'" for k in given) if given else "none"
            raise ValueError(f"give exactly one of the params 'waypoints', 'file' or 'shape' (got {which})")
        common = {"repeat": p["repeat"], "laps": p["laps"]}
        if p["shape"]:
            self.path = Path.shape(p["shape"], amplitude=p["amplitude"], period=p["period"], center=p["center"],
                                   direction=p["direction"], **common)
        elif p["file"]:
            self.path = Path.from_csv(os.path.join(self.base_dir, os.path.expanduser(p["file"])),
                                      interpolation=p["interpolation"], **common)
        else:
            rows = p["waypoints"]
            for k, row in enumerate(rows):
                if len(row) != 3:
                    raise ValueError(f"param 'waypoints': waypoints[{k}] has {len(row)} value"
                                     f"{'s' * (len(row) != 1)}, expected [time, yaw, pitch]")
            t, a, b = ([row[i] for row in rows] for i in range(3))
            self.path = Path.from_waypoints(t, a, b, interpolation=p["interpolation"],
                                            where=lambda row, column: f"param 'waypoints': waypoints[{row}]",
                                            **common)
        path = self.path
        if path.kind == "waypoints" and path.repeat and not path.closed:
            a0, b0 = path.values[0]
            a1, b1 = path.values[-1]
            self.warn(f"a repeating path should end where it starts: it ends at ({a1:g}, {b1:g}) deg and starts at "
                      f"({a0:g}, {b0:g}) deg, so each lap jumps back")

    def compute(self, time: float) -> dict[str, Any]:
        s = self.path.at(time)
        return {"yaw": s.yaw, "pitch": s.pitch, "done": s.done, "lap": s.lap, "phase": s.phase, "index": s.index,
                "duration": self.path.duration}


# -------------------------------------------------------------------------------- the recorded series
class _Series:
    """Append-only columns of floats, grown by doubling; :meth:`view` gives read-only views (O(1)).

    A view never changes afterwards: rows are only appended past it, and a buffer trimmed to
    ``limit`` rows (or a last row replaced) is a new buffer.
    """

    def __init__(self, names: Sequence[str], limit: int):
        self.names = tuple(names)
        self.limit = limit
        self.n = 0
        self.dropped = 0
        self._data = np.empty((len(self.names), 64))

    def append(self, row: Sequence[float]) -> None:
        if self.n == self._data.shape[1]:
            keep = min(self.n, self.limit)
            grown = np.empty((len(self.names), max(64, 2 * keep)))
            grown[:, :keep] = self._data[:, self.n - keep:self.n]
            self.dropped += self.n - keep
            self._data, self.n = grown, keep
        self._data[:, self.n] = row
        self.n += 1

    def drop_last(self) -> None:
        """Forget the last row (views already given out keep it: the next row goes to a new buffer)."""
        self._data = self._data.copy()
        self.n -= 1

    def clear(self) -> None:
        self._data = np.empty((len(self.names), 64))
        self.n = self.dropped = 0

    def view(self) -> dict[str, np.ndarray]:
        start = max(0, self.n - self.limit)
        out = {}
        for k, name in enumerate(self.names):
            v = self._data[k, start:self.n]
            v.flags.writeable = False
            out[name] = v
        return out


def write_series_csv(series: Mapping[str, Any], path: str | os.PathLike[str]) -> str:
    """Write a deviation series as CSV (atomically: a temporary file renamed over the old one); its path.

    The columns are :data:`SERIES_COLUMNS` that the series has, the command ones only when a
    command was recorded; NaN (a missing measurement) is written as an empty cell.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     name = write_series_csv({"time": [0.0, 0.1], "lap": [0, 0], "desired_yaw": [1.0, 2.0],
    ...                              "actual_yaw": [0.5, float("nan")]}, os.path.join(folder, "s.csv"))
    ...     print(open(name).read().strip())
    time,lap,desired_yaw,actual_yaw
    0,0,1,0.5
    0.1,0,2,
    """
    target = os.path.abspath(os.fspath(path))
    columns = [c for c in SERIES_COLUMNS if c in series and
               not (c.startswith("command_") and not np.any(np.isfinite(np.asarray(series[c], dtype=float))))]
    data = [np.asarray(series[c], dtype=float) for c in columns]
    with atomic_path(target) as tmp, open(tmp, "w", newline="", encoding="utf-8") as fh:
        out = csv.writer(fh, lineterminator="\n")
        out.writerow(columns)
        for row in zip(*data):
            out.writerow(["" if not math.isfinite(v) else (int(v) if c == "lap" else f"{v:.10g}")
                          for c, v in zip(columns, row)])
    return target


def _write_outputs(job: tuple) -> list[str]:
    """The figure and the CSV of a series (module level: a worker process runs it too); the files written."""
    figure, formats, csv_path, title, series, lap_rms = job
    written: list[str] = []
    if figure:
        from ..plot.output import save_figure
        from .trajectory_plot import trajectory_figure

        fig = trajectory_figure(series, title=title or None, lap_rms=lap_rms)
        written += save_figure(fig, figure, formats)
    if csv_path:
        written.append(write_series_csv(series, csv_path))
    return written


class _Stats:
    """Running sums of squared errors (yaw, pitch) and the largest error norm, O(1) per sample."""

    __slots__ = ("n", "yaw", "pitch", "max")

    def __init__(self) -> None:
        self.n, self.yaw, self.pitch, self.max = 0, 0.0, 0.0, 0.0

    def add(self, ey: float, ep: float) -> None:
        self.n += 1
        self.yaw += ey * ey
        self.pitch += ep * ep
        self.max = max(self.max, math.hypot(ey, ep))

    def remove(self, ey: float, ep: float, previous_max: float) -> None:
        """Take back the last sample added (a recompute); ``previous_max`` is the max before it."""
        self.n -= 1
        self.max = previous_max
        self.yaw -= ey * ey
        self.pitch -= ep * ep

    def rms(self, which: str = "both") -> float:
        if self.n <= 0:
            return math.nan
        total = {"yaw": self.yaw, "pitch": self.pitch}.get(which, self.yaw + self.pitch)
        return math.sqrt(max(total, 0.0) / self.n)


# ------------------------------------------------------------------------------- trajectory.deviation
class Deviation(Node):
    """Desired against actual yaw and pitch by time: the error, its RMS and maximum, per lap, a figure and a CSV.

    Each compute is one sample at ``time`` (s): the error is desired - actual (deg; positive: the
    robot is short of the target in that angle), its norm the distance in (yaw, pitch).  RMS and
    maximum are over every sample so far with a finite measurement (a NaN actual is kept in the
    series as a gap and counted in ``invalid``); ``lap_rms`` is the RMS of each lap of a repeating
    path (wire ``lap`` from ``trajectory.path``).  ``delay`` pairs each actual with the desired of
    that many computes before (a measurement that lags the command).  The same time again
    replaces the last sample; a time that goes back restarts the record.

    With ``path`` (and ``csv``) set, the figure (:func:`.trajectory_plot.trajectory_figure`: yaw and
    pitch by time, desired against actual, the deviation below, the authors' form) and the CSV
    of the series are written at close, and also at each lap end with ``at_laps`` and every
    ``every`` seconds of the input time; a figure takes a few hundred milliseconds, so a live
    loop that rewrites it should set ``background``, which writes them in a worker process.
    """

    type_name = "trajectory.deviation"
    path = Param("", type=str, doc="figure file without or with suffix (relative to the graph file); '': none")
    formats = Param(["png"], type=list[str], doc="image formats, one file each")
    csv = Param("", type=str, doc="CSV file of the series (relative to the graph file); '': none")
    every = Param(0.0, type=float, unit="s", doc="also rewrite figure and CSV every this many seconds of the time "
                                                 "input (0: never; they are always written at close)")
    at_laps = Param(False, type=bool, doc="also rewrite figure and CSV when a lap ends")
    title = Param("", type=str, doc="figure title (default: desired vs actual, with the RMS)")
    delay = Param(0, type=int, doc="compare each actual with the desired this many computes before")
    history = Param(200_000, type=int, doc="samples kept in the series and figure (the RMS counts all)")
    background = Param(False, type=bool, doc="write figure and CSV in a worker process (a live loop's tick never waits)")

    time = Input(type=float, unit="s", doc="the sample's time (core.timer's elapsed)")
    desired_yaw = Input(type=float, unit="deg", doc="desired yaw (trajectory.path's yaw)")
    desired_pitch = Input(type=float, unit="deg", doc="desired pitch")
    actual_yaw = Input(type=float, unit="deg", doc="measured yaw (kinematics.forward's alpha)")
    actual_pitch = Input(type=float, unit="deg", doc="measured pitch (kinematics.forward's beta)")
    lap = Input(0, type=int, doc="the desired trajectory's lap (trajectory.path's lap), for per-lap RMS")
    command_yaw = Input(None, type=float, unit="deg", doc="optional: the yaw commanded (control.correct's), plotted too")
    command_pitch = Input(None, type=float, unit="deg", doc="optional: the pitch commanded")

    error_yaw = Output(type=float, unit="deg", doc="desired - actual yaw now (NaN without a measurement)")
    error_pitch = Output(type=float, unit="deg", doc="desired - actual pitch now")
    error = Output(type=float, unit="deg", doc="the error's norm now, hypot(yaw, pitch)")
    rms_yaw = Output(type=float, unit="deg", doc="RMS yaw error so far")
    rms_pitch = Output(type=float, unit="deg", doc="RMS pitch error so far")
    rms = Output(type=float, unit="deg", doc="RMS of the error's norm so far")
    max = Output(type=float, unit="deg", doc="largest error norm so far")
    lap_rms = Output(type=list[float], unit="deg", doc="RMS of the error's norm in each lap (the last: the one running)")
    samples = Output(type=int, doc="samples recorded (with and without a measurement)")
    invalid = Output(type=int, doc="samples without a finite measurement")
    series = Output(type=dict, doc="{time, lap, desired_yaw, ..., error_pitch, command_yaw, command_pitch}: arrays")
    files = Output(type=list[str], doc="the figure and CSV files (written or to be written)")

    def setup(self) -> None:
        p = self.params
        for name in ("delay",):
            if p[name] < 0:
                raise ValueError(f"param '{name}': expected >= 0 computes, got {p[name]}")
        if p["history"] < 1:
            raise ValueError(f"param 'history': expected at least 1 sample, got {p['history']}")
        if not p["every"] >= 0:
            raise ValueError(f"param 'every': expected >= 0 s, got {p['every']}")
        self._formats = check_formats(p["formats"]) if p["path"] else []
        self._figure = resolve_path(self.base_dir, p["path"]) if p["path"] else ""
        self._csv = resolve_path(self.base_dir, p["csv"]) if p["csv"] else ""
        self._files = (planned_files(self._figure, self._formats) if self._figure else []) + \
            ([self._csv] if self._csv else [])
        self._series = _Series(SERIES_COLUMNS, p["history"])
        self._waiting: deque[tuple[float, float, float, float, float, float]] = deque()
        self._restart()
        self._writer: ProcessWriter | None = None
        if p["background"] and (self._figure or self._csv):
            self._writer = ProcessWriter(_write_outputs, f"trajectory.deviation {self.id}")

    def _restart(self) -> None:
        self._series.clear()
        self._waiting.clear()
        self._stats = _Stats()
        self._laps: dict[int, _Stats] = {}
        self._invalid = 0
        self._last_time: float | None = None     # the last compute's time
        self._undo: tuple | None = None          # what the last compute did: (desired paired, sample) or None
        self._sample_lap: int | None = None      # the lap of the last sample
        self._written_at: float | None = None    # series time of the last write (or of the first sample)
        self._unwritten = False
        self._warned_invalid = False

    def compute(self, time: float, desired_yaw: float, desired_pitch: float, actual_yaw: float, actual_pitch: float,
                lap: int, command_yaw: Any, command_pitch: Any) -> dict[str, Any]:
        self._report_background()
        now = float(time)
        if not math.isfinite(now):
            raise ValueError(f"input 'time': expected a finite number of seconds, got {time}")
        for port, v in (("desired_yaw", desired_yaw), ("desired_pitch", desired_pitch)):
            if not math.isfinite(float(v)):
                raise ValueError(f"input {port!r}: the desired angle must be finite, got {v}")
        if self._last_time is not None and now < self._last_time:
            self.warn(f"time went back from {self._last_time:g} s to {now:g} s: the record restarts")
            self._restart()
        elif self._last_time is not None and now == self._last_time:
            self._take_back()                     # a recompute in the same tick replaces the last sample
        self._last_time = now
        cy = math.nan if command_yaw is None else float(command_yaw)
        cp = math.nan if command_pitch is None else float(command_pitch)
        self._waiting.append((now, float(desired_yaw), float(desired_pitch), cy, cp, int(lap)))
        if len(self._waiting) <= self.params["delay"]:
            self._undo = None
            return self._outputs(math.nan, math.nan)           # no desired old enough to compare with yet
        paired = self._waiting.popleft()
        t, dy, dp, cy, cp, lap = paired
        ay, ap = float(actual_yaw), float(actual_pitch)
        ey, ep = dy - ay, dp - ap
        valid = math.isfinite(ey) and math.isfinite(ep)
        maxima = (self._stats.max, self._laps[lap].max if lap in self._laps else 0.0)
        if valid:
            self._stats.add(ey, ep)
            self._laps.setdefault(lap, _Stats()).add(ey, ep)
        else:
            ey = ep = math.nan
            self._invalid += 1
            if not self._warned_invalid:
                self.warn(f"the actual yaw/pitch at {t:g} s is not a finite number ({ay}, {ap}): kept as a gap, "
                          f"left out of the RMS (see the output 'invalid')")
                self._warned_invalid = True
        lap_ended = self._sample_lap is not None and lap != self._sample_lap
        self._undo = (paired, valid, ey, ep, maxima, self._sample_lap, self._unwritten)
        self._sample_lap = lap
        self._series.append((t, lap, dy, dp, ay, ap, ey, ep, cy, cp))
        self._unwritten = True
        p = self.params
        if self._figure or self._csv:
            if self._written_at is None:
                self._written_at = t                           # the clock of 'every' starts at the first sample
            if (p["at_laps"] and lap_ended) or (p["every"] > 0 and t - self._written_at >= p["every"]):
                self._write(t)
        return self._outputs(ey, ep)

    def _take_back(self) -> None:
        """Undo the last compute: its desired waits no more, and the sample it made, if any, is removed."""
        if self._undo is None:                    # it only queued its desired (a delay not yet filled)
            self._waiting.pop()
            return
        paired, valid, ey, ep, maxima, previous_lap, unwritten = self._undo
        lap = paired[5]
        if valid:
            self._stats.remove(ey, ep, maxima[0])
            self._laps[lap].remove(ey, ep, maxima[1])
            if self._laps[lap].n == 0:
                del self._laps[lap]
        else:
            self._invalid -= 1
        self._series.drop_last()
        if self.params["delay"] > 0:              # its own desired still waits; the one it paired waits again
            self._waiting.pop()
            self._waiting.appendleft(paired)
        self._sample_lap = previous_lap
        self._unwritten = unwritten or self._unwritten
        self._undo = None

    def _outputs(self, ey: float, ep: float) -> dict[str, Any]:
        s = self._stats
        return {"error_yaw": ey, "error_pitch": ep, "error": math.hypot(ey, ep), "rms_yaw": s.rms("yaw"),
                "rms_pitch": s.rms("pitch"), "rms": s.rms(), "max": s.max if s.n else math.nan,
                "lap_rms": [self._laps[k].rms() for k in sorted(self._laps)], "samples": self._series.n +
                self._series.dropped, "invalid": self._invalid, "series": self._series.view(), "files": self._files}

    # -- files ---------------------------------------------------------------------------------
    def _write(self, t: float | None) -> None:
        job = (self._figure, self._formats, self._csv, self.params["title"], self._series.view(),
               [self._laps[k].rms() for k in sorted(self._laps)])
        if self._writer is not None:
            self._writer.submit(job)
        else:
            self._files = _write_outputs(job)
        if t is not None:
            self._written_at = t
        self._unwritten = False

    def _report_background(self) -> None:
        if self._writer is None:
            return
        done = self._writer.collect(self.warn, self._figure or self._csv)
        if done:
            self._files = done[-1]

    def close(self) -> None:
        if getattr(self, "_unwritten", False) and (self._figure or self._csv) and self._series.n:
            self._write(None)
        if getattr(self, "_writer", None) is not None:
            self._writer.close()
            self._report_background()
