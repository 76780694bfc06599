"""``control.thermal_track``: find the warmest target in view (a scan), then keep it centred (extremum seeking).

The paper: "By entering the thermal property of the target, the proposed robot can track the
objective" with the infrared thermometer on the end effector.  An MLX90614 reads one object
temperature over its field of view (90 deg for the xAA, at half sensitivity), so a small target
is a wide, low bump in the reading as the sensor axis sweeps past it; the tracker finds the bump's
top.

Modes (``mode`` output):

* ``scan``: a spiral (from the middle of the ranges; a re-scan from where the target was last
  seen) or a raster (boustrophedon rows ``step`` apart) over ``yaw_range`` x ``pitch_range``, at
  ``speed`` deg/s, starting with a move from the current pose (the command never jumps).  Each
  reading is recorded with the pose actually reached (the ``yaw`` and ``pitch`` inputs), so a
  lagging robot does not bias the map.  The scan ends at the pattern's end, or early when a
  reading is ``found`` degC above ambient (the ``ambient`` param, else the coldest reading so
  far; not with a target temperature).  Then the ambient temperature is estimated (unless the
  ``ambient`` param gives it): a least-squares fit of the readings to ``ambient + A * w``, ``w``
  the field of view's response (below) about the warmest pose.
* ``approach``: to the best scanned pose at ``speed``; ``track`` once the reached pose is within
  ``settle`` deg (or 2 s after the command got there).  The best pose is the warmest reading's;
  with ``target_temperature`` ("the thermal property of the target"), the warm region whose
  temperature is closest to it: of the scan's local maxima (the warmest within
  ``max(step, fov / 4)``) at least ``min_contrast`` above ambient, the one nearest the target
  temperature, if within ``tolerance`` of it.  (With a wide field of view the reading is the
  object's temperature only when the object fills the field; else give the temperature the
  sensor reads when centred on it.)  A scan whose best reading is less than ``min_contrast``
  above ambient, or with no region within ``tolerance``, found nothing: ``lost``.
* ``track``: a circular dither of ``dither`` deg and period ``period`` s about a centre; every
  tick, a least-squares plane ``T = c + g . (p - p_mean)`` over the last period's readings (at
  the reached poses ``p``) gives the gradient ``g``, and, taking the response near its top as a
  Gaussian of the field of view's width (``sigma = fov / (2 sqrt(2 ln 2))``: half the
  sensitivity at ``fov / 2`` off axis), the peak is estimated at
  ``p_mean + sigma^2 g / (c - ambient)`` (a Newton step on the log of the excess temperature).
  The centre moves toward that estimate at a rate of ``gain`` per dither period (at most
  ``track_speed`` deg/s); ``error`` is the estimate's distance from the centre.  With a target
  temperature the climb is the same: it stays on the chosen region's own peak.
* ``lost``: for ``lost_ticks`` consecutive readings the temperature was back near ambient (less
  than ``max(min_contrast, lost_fraction * (reference - ambient))`` above it, the reference
  following the tracked temperature over ten dither periods), or, with a target temperature, more
  than ``tolerance`` from that; for one tick the command holds, then a re-scan starts.

A stale reading, a non-finite one, one outside -273.15..10000 degC, or a non-finite reached pose is
not recorded and counts toward nothing (it breaks a run of lost readings); the command is always
finite and inside the ranges.  Time comes from the ``time`` input while it is finite and
increasing, else from the ticks' dt; the node expires itself every tick.
"""
from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from flowgraph.node import Input, Node, Output, Param

from ._readings import Clock, flag, number

__all__ = ["ThermalTrack", "scan_path", "fov_sigma"]

SCAN, APPROACH, TRACK, LOST = "scan", "approach", "track", "lost"
_T_MIN, _T_MAX = -273.15, 10000.0


def fov_sigma(fov: float) -> float:
    """The standard deviation (deg) of a Gaussian at half its height ``fov / 2`` off axis.

    >>> round(fov_sigma(90.0), 3)
    38.219
    """
    return fov / (2.0 * math.sqrt(2.0 * math.log(2.0)))


def scan_path(pattern: str, yaw_range: tuple[float, float], pitch_range: tuple[float, float], step: float,
              centre: tuple[float, float] | None = None) -> np.ndarray:
    """The scan's waypoints (k x 2, yaw and pitch in deg), to be followed in order along straight segments.

    ``raster``: rows ``step`` apart from the lowest pitch to the highest, alternately left to right
    and back.  ``spiral``: an Archimedean spiral from ``centre`` (default the middle) with turns
    ``step`` apart, out to the farthest corner; its parts outside the ranges are left out (the
    segment joining two parts lies inside, the ranges being a rectangle).  Every point of the
    ranges is within ``step / 2`` of the raster, and within ``step`` of the spiral (the corners are
    its farthest points), which is shorter: over +-30 deg with 20 deg turns, 229 deg of path
    against 300.

    >>> scan_path("raster", (-10, 10), (0, 10), 10).tolist()
    [[-10.0, 0.0], [10.0, 0.0], [10.0, 10.0], [-10.0, 10.0]]
    >>> p = scan_path("spiral", (-10, 10), (-10, 10), 5)
    >>> p[0].tolist(), bool(np.all(np.abs(p) <= 10)), len(p) > 50
    ([0.0, 0.0], True, True)
    """
    y0, y1 = sorted(map(float, yaw_range))
    p0, p1 = sorted(map(float, pitch_range))
    if pattern == "raster":
        rows = max(1, math.ceil((p1 - p0) / step - 1e-9) + 1)
        pitches = np.linspace(p0, p1, rows) if rows > 1 else np.array([0.5 * (p0 + p1)])
        points = []
        for k, p in enumerate(pitches):
            a, b = (y0, y1) if k % 2 == 0 else (y1, y0)
            points += [(a, p), (b, p)]
        return np.array(points, float)
    cx, cy = centre if centre is not None else (0.5 * (y0 + y1), 0.5 * (p0 + p1))
    cx, cy = min(max(cx, y0), y1), min(max(cy, p0), p1)
    reach = max(math.hypot(x - cx, y - cy) for x in (y0, y1) for y in (p0, p1))
    phi_end = 2.0 * math.pi * reach / step
    points = [(cx, cy)]
    phi = 0.0
    while phi < phi_end:
        r = step * phi / (2.0 * math.pi)
        phi += min(0.35, 1.0 / max(r, 1e-9))          # about 1 deg of arc per point, at most 20 deg of turn
        r = step * phi / (2.0 * math.pi)
        x, y = cx + r * math.cos(phi), cy + r * math.sin(phi)
        if y0 <= x <= y1 and p0 <= y <= p1:
            points.append((x, y))
    return np.array(points, float)


class _Path:
    """A polyline followed by arc length: ``at(s)`` and ``length``."""

    def __init__(self, points: np.ndarray):
        keep = np.concatenate([[True], np.any(np.diff(points, axis=0) != 0, axis=1)])
        self.points = points[keep]
        seg = np.hypot(*np.diff(self.points, axis=0).T) if len(self.points) > 1 else np.zeros(0)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = float(self.s[-1])

    def at(self, s: float) -> np.ndarray:
        if s >= self.length or len(self.points) == 1:
            return self.points[-1].copy()
        return np.array([np.interp(s, self.s, self.points[:, 0]), np.interp(s, self.s, self.points[:, 1])])


def _limited(v: np.ndarray, limit: float) -> np.ndarray:
    """``v`` scaled down to length ``limit`` if longer; zeros if not finite."""
    if not np.all(np.isfinite(v)):
        return np.zeros(2)
    n = math.hypot(float(v[0]), float(v[1]))
    return v * (limit / n) if n > limit else v


def _list_input(doc: str, unit: str | None = None, type: Any = float, default: Any = None) -> Input:
    return Input(default, type=type, unit=unit, access="list", doc=doc)


class ThermalTrack(Node):
    """Scan for the warmest target (or one of a given temperature), approach it, keep it centred by extremum seeking.

    ``mode`` is scan, approach, track or lost (then a re-scan); ``yaw`` and ``pitch`` are the
    command (deg), always finite and inside the ranges.  See :mod:`flowgraph_nodes.control.thermal`.
    """

    type_name = "control.thermal_track"
    yaw_range = Param([-30.0, 30.0], type=list[float], unit="deg", doc="the workspace's yaw [min, max]")
    pitch_range = Param([-30.0, 30.0], type=list[float], unit="deg", doc="the workspace's pitch [min, max]")
    pattern = Param("spiral", type=str, choices=("spiral", "raster"), doc="the scan: a spiral from the middle, or rows")
    step = Param(20.0, type=float, unit="deg", doc="the scan's spacing: between rows, or between spiral turns")
    speed = Param(30.0, type=float, unit="deg/s", doc="scan and approach speed")
    fov = Param(90.0, type=float, unit="deg", doc="the sensor's field of view, full angle at half sensitivity "
                                                 "(MLX90614xAA: 90)")
    ambient = Param(math.nan, type=float, unit="degC", doc="the ambient temperature; nan: estimated from each scan")
    found = Param(5.0, type=float, unit="degC", doc="a reading this far above ambient (or the scan's coldest) ends "
                                                   "the scan early (.inf: never)")
    min_contrast = Param(0.3, type=float, unit="degC", doc="the least excess over ambient that is a target")
    tolerance = Param(2.0, type=float, unit="degC", doc="with target_temperature: how close a reading must be to it")
    dither = Param(5.0, type=float, unit="deg", doc="tracking: the dither circle's radius")
    period = Param(1.0, type=float, unit="s", doc="tracking: the dither period (the gradient's window)")
    gain = Param(1.0, type=float, doc="tracking: the fraction of the estimated offset corrected per dither period")
    track_speed = Param(20.0, type=float, unit="deg/s", doc="tracking: the centre's largest speed")
    settle = Param(2.0, type=float, unit="deg", doc="approach: tracking starts when the pose is this close")
    lost_fraction = Param(0.3, type=float, doc="a reading less than this fraction of the tracked excess over "
                                               "ambient is 'near ambient'")
    lost_ticks = Param(25, type=int, doc="consecutive near-ambient readings that lose the target")

    temperature = _list_input("the IR thermometer's object temperature over its field of view", "degC")
    yaw = _list_input("the yaw actually reached (e.g. the forward model of the measured positions)", "deg")
    pitch = _list_input("the pitch actually reached", "deg")
    target_temperature = _list_input("the target's thermal property: track the reading closest to it "
                                     "(default: the warmest)", "degC")
    stale = _list_input("the reading is stale: not used", type=bool, default=False)
    time = _list_input("time of the reading; default: the sum of the ticks' dt", "s")

    yaw_command = Output(type=float, unit="deg", doc="yaw to command")
    pitch_command = Output(type=float, unit="deg", doc="pitch to command")
    mode = Output(type=str, doc="scan, approach, track or lost")
    best = Output(type=np.ndarray, doc="(yaw deg, pitch deg, temperature degC) of the target: the best scanned "
                                       "reading, or while tracking the estimated peak (nan before any reading)")
    error = Output(type=float, unit="deg", doc="the command's centre from the estimated peak (nan: unknown)")
    ambient_estimate = Output(type=float, unit="degC", doc="the ambient temperature used (nan before a scan ends)")
    scans = Output(type=int, doc="scans started")

    def setup(self) -> None:
        p = self.params
        for name in ("yaw_range", "pitch_range"):
            r = p[name]
            if len(r) != 2 or not all(math.isfinite(v) for v in r) or not r[0] < r[1]:
                raise ValueError(f"param '{name}': expected [min, max] in deg with min < max, got {r}")
            if max(abs(v) for v in r) > 180:
                raise ValueError(f"param '{name}': expected angles within +-180 deg, got {r}")
        for name in ("step", "speed", "fov", "period", "gain", "track_speed", "settle", "min_contrast", "tolerance",
                     "found"):
            if not p[name] > 0 or math.isnan(p[name]) or (name != "found" and not math.isfinite(p[name])):
                raise ValueError(f"param '{name}': must be a number > 0, got {p[name]}")
        if not 0 <= p["dither"] < math.inf:
            raise ValueError(f"param 'dither': must be >= 0 deg, got {p['dither']}")
        if not 0 < p["lost_fraction"] < 1:
            raise ValueError(f"param 'lost_fraction': must be in (0, 1), got {p['lost_fraction']}")
        if p["lost_ticks"] < 1:
            raise ValueError(f"param 'lost_ticks': must be >= 1, got {p['lost_ticks']}")
        if not (math.isnan(p["ambient"]) or _T_MIN <= p["ambient"] <= _T_MAX):
            raise ValueError(f"param 'ambient': expected a temperature in degC (or nan), got {p['ambient']}")
        self._lo = np.array([p["yaw_range"][0], p["pitch_range"][0]], float)
        self._hi = np.array([p["yaw_range"][1], p["pitch_range"][1]], float)
        self._sigma = fov_sigma(p["fov"])
        self._clock = Clock()
        self._mode = SCAN
        self._cmd: np.ndarray | None = None
        self._path: _Path | None = None
        self._s = 0.0
        self._samples: list[tuple[float, float, float]] = []
        self._coldest = math.inf
        self._scans = 0
        self._ambient = p["ambient"]
        self._best = np.full(3, math.nan)
        self._goal = np.zeros(2)
        self._arrived: float | None = None
        self._centre = np.zeros(2)
        self._phase = 0.0
        self._window: deque[tuple[float, float, float, float]] = deque()
        self._reference = math.nan
        self._lost_run = 0
        self._error = math.nan
        self._rescan_from: np.ndarray | None = None

    def tick(self, dt: float) -> bool:
        self._clock.tick(dt)
        return True

    def compute(self, temperature: Any, yaw: Any, pitch: Any, target_temperature: Any, stale: Any,
                time: Any) -> dict[str, Any]:
        T = number(temperature, "temperature")
        ya = number(yaw, "yaw")
        pi = number(pitch, "pitch")
        target = number(target_temperature, "target_temperature")
        is_stale = flag(stale, "stale")
        t = number(time, "time")
        dt, now = self._clock.step(t)
        if T is None or is_stale or not _T_MIN <= T <= _T_MAX:      # nan fails the comparison too
            T = None
        if target is not None and not _T_MIN <= target <= _T_MAX:
            target = None
        pose = None
        if ya is not None and pi is not None and abs(ya) <= 360 and abs(pi) <= 360:   # nan fails too
            pose = np.array([ya, pi])
        if self._cmd is None:                      # the first compute: start from where the robot is
            self._cmd = np.clip(pose if pose is not None else 0.5 * (self._lo + self._hi), self._lo, self._hi)
            self._start_scan(None)

        mode = self._mode
        if mode == LOST:
            self._start_scan(self._rescan_from)
        if self._mode == SCAN:
            self._scan(dt, T, pose, target)
        elif self._mode == APPROACH:
            self._approach(dt, now, pose)
        elif self._mode == TRACK:
            self._track(dt, now, T, pose, target)
        cmd = np.clip(self._cmd, self._lo, self._hi)
        if not np.all(np.isfinite(cmd)):          # never: every step is checked; but a command must be finite
            cmd = np.clip(self._centre, self._lo, self._hi)
        self._cmd = cmd
        return {"yaw_command": float(cmd[0]), "pitch_command": float(cmd[1]), "mode": self._mode,
                "best": self._best.copy(), "error": self._error, "ambient_estimate": self._ambient,
                "scans": self._scans}

    # -- scan -----------------------------------------------------------------------------------
    def _start_scan(self, centre: np.ndarray | None) -> None:
        p = self.params
        pattern = scan_path(p["pattern"], p["yaw_range"], p["pitch_range"], p["step"],
                            None if centre is None else (float(centre[0]), float(centre[1])))
        self._path = _Path(np.vstack([self._cmd[None, :], pattern]))
        self._s = 0.0
        self._samples = []
        self._coldest = math.inf
        self._scans += 1
        self._mode = SCAN
        self._error = math.nan
        if math.isnan(p["ambient"]):
            self._ambient = math.nan

    def _scan(self, dt: float, T: float | None, pose: np.ndarray | None, target: float | None) -> None:
        assert self._path is not None
        if T is not None and pose is not None:
            self._samples.append((float(pose[0]), float(pose[1]), T))
            self._coldest = min(self._coldest, T)
            held = self._best[2]          # the best so far, for the output (the scan's end decides)
            if len(self._samples) == 1 or (T > held if target is None else abs(T - target) < abs(held - target)):
                self._best = np.array([pose[0], pose[1], T], float)
        self._s += self.params["speed"] * dt
        self._cmd = self._path.at(self._s)
        early = False
        if T is not None and pose is not None and target is None:
            base = self._coldest if math.isnan(self.params["ambient"]) else self.params["ambient"]
            early = T - base >= self.params["found"]
        if early or self._s >= self._path.length:
            self._finish_scan(target)

    def _finish_scan(self, target: float | None) -> None:
        if not self._samples:
            self._lose(None)
            return
        samples = np.array(self._samples)
        warmest = samples[int(np.argmax(samples[:, 2]))]
        if math.isnan(self.params["ambient"]):
            self._ambient = self._estimate_ambient(warmest[:2])
        contrast = self.params["min_contrast"]
        if target is None:
            best = warmest
            ok = best[2] - self._ambient >= contrast
        else:
            peaks = samples[self._local_maxima(samples)]
            peaks = peaks[peaks[:, 2] - self._ambient >= contrast]
            if len(peaks) == 0:
                best, ok = warmest, False
            else:
                best = peaks[int(np.argmin(np.abs(peaks[:, 2] - target)))]
                ok = abs(best[2] - target) <= self.params["tolerance"]
        self._best = best.copy()
        if not ok:
            self._lose(None)
            return
        self._goal = np.clip(best[:2], self._lo, self._hi)
        self._arrived = None
        self._mode = APPROACH

    def _local_maxima(self, samples: np.ndarray) -> np.ndarray:
        """Indices of the samples that are the warmest within max(step, fov / 4) of themselves (first of ties)."""
        r = max(self.params["step"], 0.25 * self.params["fov"])
        xy, T = samples[:, :2], samples[:, 2]
        out = []
        for i in range(len(samples)):
            near = np.flatnonzero(np.sum((xy - xy[i]) ** 2, axis=1) <= r * r)
            top = near[T[near] >= T[i]]
            if top.size == 0 or (T[top].max() == T[i] and top.min() >= i):
                out.append(i)
        return np.array(out, dtype=int)

    def _estimate_ambient(self, at: np.ndarray) -> float:
        """Least squares of the readings to ambient + A * w, w the Gaussian response about ``at``; clipped
        to at most the coldest reading."""
        s = np.array(self._samples)
        T = s[:, 2]
        coldest = float(T.min())
        w = np.exp(-np.sum((s[:, :2] - at) ** 2, axis=1) / (2.0 * self._sigma ** 2))
        if len(T) >= 3 and float(np.ptp(w)) > 0.05:
            A = np.column_stack([np.ones_like(w), w])
            with np.errstate(all="ignore"):
                (ambient, amplitude), *_ = np.linalg.lstsq(A, T, rcond=None)
            if math.isfinite(ambient) and amplitude > 0:
                spread = float(T.max()) - coldest
                return float(min(coldest, max(ambient, coldest - 2.0 * spread)))
        return coldest

    # -- approach -------------------------------------------------------------------------------
    def _approach(self, dt: float, now: float, pose: np.ndarray | None) -> None:
        assert self._cmd is not None
        self._cmd = self._cmd + _limited(self._goal - self._cmd, self.params["speed"] * dt)
        self._error = float(np.hypot(*(self._goal - (pose if pose is not None else self._cmd))))
        if np.allclose(self._cmd, self._goal, atol=1e-9):
            if self._arrived is None:
                self._arrived = now
            close = pose is not None and self._error <= self.params["settle"]
            if close or now - self._arrived >= 2.0:
                self._start_track()

    def _start_track(self) -> None:
        self._mode = TRACK
        self._centre = self._goal.copy()
        self._phase = 0.0
        self._window.clear()
        self._reference = float(self._best[2])
        self._lost_run = 0

    # -- track ----------------------------------------------------------------------------------
    def _track(self, dt: float, now: float, T: float | None, pose: np.ndarray | None, target: float | None) -> None:
        p = self.params
        if T is not None and pose is not None:
            self._window.append((now, float(pose[0]), float(pose[1]), T))
            if self._near_ambient(T, target):
                self._lost_run += 1
            else:
                self._lost_run = 0
        else:
            self._lost_run = 0
        while self._window and self._window[0][0] < now - p["period"]:
            self._window.popleft()
        if self._lost_run >= p["lost_ticks"]:
            self._lose(self._centre)
            return
        fit = self._gradient()
        if fit is not None:
            mean, c, g = fit
            peak = self._peak_step(c, g)
            estimate = np.clip(mean + peak, self._lo, self._hi)
            rate = min(1.0, p["gain"] * dt / p["period"])
            self._centre = self._centre + _limited(rate * (estimate - self._centre), p["track_speed"] * dt)
            self._centre = np.clip(self._centre, self._lo, self._hi)
            self._error = float(np.hypot(*(estimate - self._centre)))
            excess = c - self._ambient
            if math.isfinite(excess) and excess > 0:
                top = self._ambient + excess * math.exp(min(float(peak @ peak) / (2 * self._sigma ** 2), 1.0))
                self._best = np.array([estimate[0], estimate[1], top])
                self._reference += (c - self._reference) * min(1.0, dt / (10.0 * p["period"]))
        self._phase = (self._phase + 2.0 * math.pi * dt / p["period"]) % (2.0 * math.pi)
        self._cmd = self._centre + p["dither"] * np.array([math.cos(self._phase), math.sin(self._phase)])

    def _near_ambient(self, T: float, target: float | None) -> bool:
        p = self.params
        if target is not None and abs(T - target) > p["tolerance"]:
            return True
        margin = max(p["min_contrast"], p["lost_fraction"] * (self._reference - self._ambient))
        return not T - self._ambient >= margin        # nan: near (no reference)

    def _gradient(self) -> tuple[np.ndarray, float, np.ndarray] | None:
        """(mean pose, mean temperature, gradient degC/deg) of the least-squares plane over the window,
        or None if its poses do not span two directions (the least spread under 0.3 dither)."""
        n = len(self._window)
        if n < 5:
            return None
        w = np.array(self._window)
        xy, T = w[:, 1:3], w[:, 3]
        mean = xy.mean(axis=0)
        d = xy - mean
        with np.errstate(all="ignore"):
            sxx, sxy, syy = float(d[:, 0] @ d[:, 0]) / n, float(d[:, 0] @ d[:, 1]) / n, float(d[:, 1] @ d[:, 1]) / n
            half, det = 0.5 * (sxx + syy), sxx * syy - sxy * sxy
            least = half - math.sqrt(max(half * half - det, 0.0))      # the smaller eigenvalue
            spread = max(0.3 * self.params["dither"], 0.05) ** 2
            if not (math.isfinite(least) and least >= spread and det > 0):
                return None
            c = float(T.mean())
            e = T - c
            bx, by = float(d[:, 0] @ e) / n, float(d[:, 1] @ e) / n
            g = np.array([syy * bx - sxy * by, sxx * by - sxy * bx]) / det
        if not (math.isfinite(c) and np.all(np.isfinite(g))):
            return None
        return mean, c, g

    def _peak_step(self, c: float, g: np.ndarray) -> np.ndarray:
        """From the window's mean pose to the estimated peak, deg (a Newton step on log(T - ambient))."""
        p = self.params
        with np.errstate(all="ignore"):
            excess = max(c - self._ambient, p["min_contrast"]) if math.isfinite(self._ambient) else p["min_contrast"]
            return _limited(self._sigma ** 2 * g / excess, 0.5 * p["fov"])

    def _lose(self, where: np.ndarray | None) -> None:
        self._mode = LOST
        self._rescan_from = None if where is None else where.copy()
        self._error = math.nan
        self._lost_run = 0
