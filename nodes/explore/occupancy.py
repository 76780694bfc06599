"""A 3D occupancy grid of the workspace in log-odds, updated by range readings along rays.

The model is the standard occupancy-grid method (Thrun, Burgard and Fox, *Probabilistic
Robotics*, 2005, ch. 9; the defaults are OctoMap's, Hornung et al. 2013): every voxel holds the
log-odds ``l = log(p / (1 - p))`` of being occupied, 0 (p = 0.5) while unknown.  A reading adds
the inverse sensor model to each voxel it concerns and clamps the result to ``[l_min, l_max]``
(so the map stays able to change its mind):

* the voxel the ray is in when it reaches the measured distance is **occupied**: ``+l_occ``
  (the obstacle's thickness is one voxel);
* every voxel the ray crosses before it is **free**: ``+l_free`` (negative);
* voxels behind the hit, or off the ray, are not touched;
* a **miss** (distance 0, nan or inf, or beyond ``max_range``: nothing within the sensor's
  range) marks free every voxel out to ``max_range`` and nothing occupied;
* a reading closer than ``min_range`` (where an IR sensor's curve folds back), a negative
  distance, or a ray with a non-finite origin or direction changes nothing.

Traversal is exact and vectorised over all rays at once, with no Python loop over voxels or
steps: the parameters ``t`` at which a ray crosses the grid planes of each axis are computed in
closed form, sorted per ray, and each segment between two consecutive crossings lies inside one
voxel, found from its midpoint.  This visits the same voxels, in the same order, as Amanatides
and Woo's (1987) incremental traversal.  A voxel is updated at most once per ray (the (ray,
voxel) pairs are de-duplicated, so a ray grazing an edge cannot count twice); the updates of all
rays of one :meth:`OccupancyGrid.integrate` call are summed per voxel and then clamped once.

The grid covers ``[lower, lower + shape * voxel)`` with ``shape = ceil((upper - lower) / voxel)``
per axis; voxel ``(i, j, k)`` has its centre at ``lower + (i + 0.5, j + 0.5, k + 0.5) * voxel``.
Parts of rays outside the grid are ignored.

Examples
--------
A wall at x = 0.3 m, seen along +x from the origin:

>>> g = OccupancyGrid([0, -0.05, -0.05], [0.5, 0.05, 0.05], voxel=0.1)
>>> g.shape
(5, 1, 1)
>>> _ = g.integrate([[0.0, 0, 0]], [[1, 0, 0]], [0.3], max_range=0.8)
>>> g.states()[:, 0, 0].tolist()       # free, free, occupied (the ray's voxel as it reaches x = 0.3), unknown
[-1, -1, 1, 0, 0]
>>> g.occupied().round(2).tolist(), g.occupied_count, g.free_count
([[0.25, 0.0, 0.0]], 1, 2)
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ["OccupancyGrid", "OccupancyView", "logit", "DEFAULT_L_OCC", "DEFAULT_L_FREE", "DEFAULT_CLAMP"]


def logit(p: float) -> float:
    """log(p / (1 - p)): a probability as log-odds."""
    return math.log(p / (1.0 - p))


#: log-odds added at a hit: OctoMap's p_hit = 0.7
DEFAULT_L_OCC = 0.85
#: log-odds added where a ray passes: OctoMap's p_miss = 0.4
DEFAULT_L_FREE = -0.4
#: clamping thresholds: OctoMap's p = 0.12 and 0.97
DEFAULT_CLAMP = (-2.0, 3.5)

#: rays x grid planes handled at once (memory: about 50 bytes each)
_CHUNK_ELEMENTS = 400_000
#: the largest grid accepted (float32: 4 bytes a voxel)
MAX_VOXELS = 64_000_000


class OccupancyGrid:
    """Log-odds occupancy of a box of voxels; :meth:`integrate` adds range readings (module docstring).

    Parameters
    ----------
    lower, upper
        Opposite corners of the box, metres (base frame).
    voxel
        Edge of a voxel, metres.
    l_occ, l_free
        Log-odds added to the hit voxel (> 0) and to each voxel crossed before it (< 0).
    clamp
        ``(l_min, l_max)``: the log-odds are kept in this interval (l_min < 0 < l_max).
    """

    def __init__(self, lower: Sequence[float], upper: Sequence[float], voxel: float, *,
                 l_occ: float = DEFAULT_L_OCC, l_free: float = DEFAULT_L_FREE,
                 clamp: Sequence[float] = DEFAULT_CLAMP) -> None:
        lo = np.asarray(lower, dtype=float).reshape(-1)
        hi = np.asarray(upper, dtype=float).reshape(-1)
        if lo.shape != (3,) or hi.shape != (3,) or not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise ValueError(f"bounds: expected two corners of 3 finite numbers, got {lower!r} and {upper!r}")
        if not (hi > lo).all():
            raise ValueError(f"bounds: the upper corner {hi.tolist()} must exceed the lower {lo.tolist()} on every axis")
        voxel = float(voxel)
        if not (math.isfinite(voxel) and voxel > 0):
            raise ValueError(f"voxel: expected a positive size in metres, got {voxel!r}")
        shape = tuple(int(n) for n in np.maximum(np.ceil((hi - lo) / voxel - 1e-9), 1))
        if math.prod(shape) > MAX_VOXELS:
            raise ValueError(f"voxel: {voxel:g} m over bounds {lo.tolist()}..{hi.tolist()} is a grid of "
                             f"{' x '.join(map(str, shape))} = {math.prod(shape):,} voxels (at most {MAX_VOXELS:,})")
        l_min, l_max = _clamp_pair(clamp)
        if not (math.isfinite(l_occ) and l_occ > 0):
            raise ValueError(f"l_occ: expected log-odds > 0, got {l_occ!r}")
        if not (math.isfinite(l_free) and l_free < 0):
            raise ValueError(f"l_free: expected log-odds < 0, got {l_free!r}")
        self.lower = lo
        self.voxel = voxel
        self.shape: tuple[int, int, int] = shape  # type: ignore[assignment]
        self.upper = lo + np.array(shape) * voxel       # the grid's far corner (>= the upper asked for)
        self.requested_upper = hi
        self.l_occ, self.l_free = float(l_occ), float(l_free)
        self.l_min, self.l_max = l_min, l_max
        self.logodds = np.zeros(shape, dtype=np.float32)
        self._flat = self.logodds.reshape(-1)          # a view: updates go through it
        self.occupied_count = 0     # voxels with l > 0 (p > 0.5)
        self.free_count = 0         # voxels with l < 0
        self.version = 0            # +1 per integrate that changed a voxel
        self.occupied_version = 0   # +1 when the set of occupied voxels changed
        self._occupied_cache: tuple[int, np.ndarray] | None = None
        self._occupied_index = np.zeros(0, dtype=np.int64)   # sorted: kept up to date by _apply

    # -- updates -----------------------------------------------------------------------------
    def integrate(self, origins: Any, directions: Any, distances: Any, max_range: float,
                  min_range: float = 0.0) -> np.ndarray:
        """Add range readings: ray k from ``origins[k]`` along ``directions[k]`` measured ``distances[k]``.

        ``origins`` and ``directions`` are (n, 3) (or one (3,) row for all), ``distances`` (n,)
        or one number, metres.  Directions need not be unit length (they are normalised).
        Returns the flat index of the voxel each ray marked occupied, -1 where none (a miss, a
        skipped ray, or a hit outside the grid).

        Raises
        ------
        ValueError
            Shapes that do not fit, or a bad ``max_range`` / ``min_range``.  Values (nan, inf,
            zero directions) never raise: such rays are skipped or misses as the module says.
        """
        max_range = float(max_range)
        min_range = float(min_range)
        if not (math.isfinite(max_range) and max_range > 0):
            raise ValueError(f"max_range: expected a positive distance in metres, got {max_range!r}")
        if not (math.isfinite(min_range) and 0 <= min_range < max_range):
            raise ValueError(f"min_range: expected 0 <= min_range < max_range = {max_range:g}, got {min_range!r}")
        o, d, dist = _rays(origins, directions, distances)
        n = len(dist)
        hits = np.full(n, -1, dtype=np.int64)
        if n == 0:
            return hits
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            norm = np.sqrt(np.einsum("ij,ij->i", d, d))
            usable = np.isfinite(o).all(1) & np.isfinite(norm) & (norm > 1e-12)
            d = d / np.where(usable, norm, 1.0)[:, None]
            miss = ~np.isfinite(dist) | (dist == 0) | (dist > max_range)
            usable &= miss | ((dist >= min_range) & (dist > 0))
            is_hit = usable & ~miss
            length = np.where(is_hit, dist, max_range)
        rays = np.flatnonzero(usable)
        free_parts, occ_parts = [], []
        per_ray = sum(self.shape) + 3
        step = max(1, _CHUNK_ELEMENTS // per_ray)
        for start in range(0, len(rays), step):
            sel = rays[start:start + step]
            _, free, ray_occ, occ = self._traverse(o[sel], d[sel], length[sel], is_hit[sel])
            free_parts.append(free)
            occ_parts.append(occ)
            hits[sel[ray_occ]] = occ
        if rays.size:
            self._apply(np.concatenate(free_parts), np.concatenate(occ_parts))
        return hits

    def _traverse(self, o: np.ndarray, d: np.ndarray, length: np.ndarray,
                  is_hit: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The voxels of each ray in [0, length]: (ray, flat) of the free ones, (ray, flat) of the hits.

        Free voxels are de-duplicated per ray; each hit ray has at most one occupied voxel.
        Rays that miss the grid (or lie far off it, where the arithmetic overflows) give nothing.
        """
        with np.errstate(all="ignore"):
            return self._traverse_rays(o, d, length, is_hit)

    def _traverse_rays(self, o: np.ndarray, d: np.ndarray, length: np.ndarray,
                       is_hit: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        n = len(o)
        lo, hi, v = self.lower, self.upper, self.voxel
        shape = np.array(self.shape)
        # the part [t_in, t_out] of each ray inside the box (slabs; the box is half-open, [lower, upper))
        inv = 1.0 / d                                        # +-inf where a component is 0
        t0, t1 = (lo - o) * inv, (hi - o) * inv
        zero = d == 0
        inside = (o >= lo) & (o < hi)
        tmin = np.where(zero, np.where(inside, -np.inf, np.inf), np.minimum(t0, t1))
        tmax = np.where(zero, np.where(inside, np.inf, -np.inf), np.maximum(t0, t1))
        box_out = tmax.min(1)
        t_in = np.maximum(tmin.max(1), 0.0)
        t_out = np.minimum(box_out, length)
        crosses = t_in < t_out                               # false for nan too
        # a hit inside the grid marks the voxel the ray is in as it arrives there
        ends_inside = is_hit & crosses & (box_out >= length)
        # every crossing of a grid plane strictly inside (t_in, t_out), per axis, padded with inf
        columns = [t_in[:, None], t_out[:, None]]
        for a in range(3):
            u_in = (o[:, a] + d[:, a] * t_in - lo[a]) / v
            u_out = (o[:, a] + d[:, a] * t_out - lo[a]) / v
            first = np.floor(np.minimum(u_in, u_out)) + 1
            last = np.ceil(np.maximum(u_in, u_out)) - 1
            count = np.where(crosses & ~zero[:, a], np.clip(last - first + 1, 0, shape[a] + 1), 0).astype(np.int64)
            m = int(count.max()) if n else 0
            if m == 0:
                continue
            k = first[:, None] + np.arange(m)[None, :]
            t = np.clip((lo[a] + k * v - o[:, a, None]) * inv[:, a, None], t_in[:, None], t_out[:, None])
            t[np.arange(m)[None, :] >= count[:, None]] = np.inf
            columns.append(t)
        ts = np.concatenate(columns, axis=1)
        ts[~crosses] = np.inf
        ts.sort(axis=1)
        # each segment between consecutive crossings lies in one voxel: the one of its midpoint
        a_, b_ = ts[:, :-1], ts[:, 1:]
        valid = np.isfinite(b_) & (b_ - a_ > 1e-9 * v)
        ray_idx, seg_idx = np.nonzero(valid)                 # per ray, in the order the ray passes
        tm = 0.5 * (a_[ray_idx, seg_idx] + b_[ray_idx, seg_idx])
        p = o[ray_idx] + d[ray_idx] * tm[:, None]
        ijk = np.clip(np.floor((p - lo) / v).astype(np.int64), 0, shape - 1)
        flat = np.ravel_multi_index(ijk.T, self.shape)
        # the occupied voxel of a hit ray: its last segment's
        hit_flat = np.full(n, -1, dtype=np.int64)
        if ray_idx.size:
            last_of_ray = np.ones(ray_idx.size, dtype=bool)
            last_of_ray[:-1] = ray_idx[1:] != ray_idx[:-1]
            lr = ray_idx[last_of_ray]
            take = ends_inside[lr]
            hit_flat[lr[take]] = flat[last_of_ray][take]
        keep = flat != hit_flat[ray_idx]
        size = math.prod(self.shape)
        keys = _sorted_unique(ray_idx[keep] * size + flat[keep])  # once per (ray, voxel)
        ray_occ = np.flatnonzero(hit_flat >= 0)
        return keys // size, keys % size, ray_occ, hit_flat[ray_occ]

    def _apply(self, free: np.ndarray, occ: np.ndarray) -> None:
        """Add l_free at each free entry and l_occ at each occupied one (repeats add up), then clamp."""
        if free.size == 0 and occ.size == 0:
            return
        index = np.concatenate([free, occ])
        weights = np.concatenate([np.full(free.size, self.l_free), np.full(occ.size, self.l_occ)])
        # per voxel, the sum of its updates (a sort: numpy's hashing np.unique is slower here)
        order = np.argsort(index, kind="stable")
        index, weights = index[order], weights[order]
        starts = np.ones(index.size, dtype=bool)
        starts[1:] = index[1:] != index[:-1]
        voxels = index[starts]
        delta = np.bincount(np.cumsum(starts) - 1, weights=weights, minlength=voxels.size)
        old = self._flat[voxels]
        new = np.clip(old + delta, self.l_min, self.l_max).astype(np.float32)
        self._flat[voxels] = new
        was_occ, now_occ = old > 0, new > 0
        self.occupied_count += int(now_occ.sum()) - int(was_occ.sum())
        self.free_count += int((new < 0).sum()) - int((old < 0).sum())
        self.version += 1
        flipped = was_occ != now_occ
        if flipped.any():                   # the occupied set, updated in O(K) rather than a scan of the grid
            lost = voxels[flipped & was_occ]                 # all in the (sorted) index
            gained = voxels[flipped & now_occ]               # none in it
            index = self._occupied_index
            if lost.size:
                index = np.delete(index, np.searchsorted(index, lost))
            if gained.size:
                index = np.insert(index, np.searchsorted(index, gained), gained)
            self._occupied_index = index
            self.occupied_version += 1

    # -- reading -----------------------------------------------------------------------------
    def probability(self) -> np.ndarray:
        """p = 1 - 1 / (1 + exp(l)) of every voxel (0.5 where unknown), float32, the grid's shape."""
        return (1.0 / (1.0 + np.exp(-self.logodds.astype(np.float64)))).astype(np.float32)

    def states(self) -> np.ndarray:
        """Per voxel: 1 occupied (p > 0.5), -1 free (p < 0.5), 0 unknown; int8, the grid's shape."""
        return np.sign(self.logodds).astype(np.int8)

    def centres(self, flat: Any) -> np.ndarray:
        """Centres (K, 3) in metres of voxels given by flat index."""
        ijk = np.stack(np.unravel_index(np.asarray(flat, dtype=np.int64), self.shape), axis=-1)
        return self.lower + (ijk + 0.5) * self.voxel

    def occupied_index(self, threshold: float = 0.5) -> np.ndarray:
        """Flat indices of the voxels with p > threshold, ascending."""
        if threshold == 0.5:
            return self._occupied_index.copy()
        return np.flatnonzero(self._flat > logit(_probability(threshold)))

    def occupied(self, threshold: float = 0.5) -> np.ndarray:
        """Centres (K, 3) of the voxels with p > threshold (read-only; cached until the set changes)."""
        if threshold != 0.5:
            return self.centres(self.occupied_index(threshold))
        cache = self._occupied_cache
        if cache is None or cache[0] != self.occupied_version:
            centres = self.centres(self.occupied_index())
            centres.flags.writeable = False
            self._occupied_cache = cache = (self.occupied_version, centres)
        return cache[1]

    def free(self, threshold: float = 0.5) -> np.ndarray:
        """Centres (K, 3) of the voxels with p < threshold (never-seen voxels, p = 0.5, are not free)."""
        limit = 0.0 if threshold == 0.5 else logit(_probability(threshold))
        return self.centres(np.flatnonzero(self._flat < limit))

    def index_of(self, points: Any) -> np.ndarray:
        """Flat index of the voxel holding each point (K, 3); -1 outside the grid."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        with np.errstate(invalid="ignore"):
            ijk = np.floor((p - self.lower) / self.voxel)
            ok = np.isfinite(ijk).all(1) & (ijk >= 0).all(1) & (ijk < np.array(self.shape)).all(1)
        out = np.full(len(p), -1, dtype=np.int64)
        if ok.any():
            out[ok] = np.ravel_multi_index(ijk[ok].astype(np.int64).T, self.shape)
        return out

    # -- files -------------------------------------------------------------------------------
    def to_arrays(self) -> dict[str, np.ndarray]:
        """The grid as plain arrays (sparse: only the voxels seen), for ``np.savez``."""
        seen = np.flatnonzero(self._flat)
        return {"lower": self.lower.copy(), "upper": self.requested_upper.copy(), "voxel": np.array(self.voxel),
                "model": np.array([self.l_occ, self.l_free, self.l_min, self.l_max]),
                "index": seen, "logodds": self._flat[seen].copy()}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, Any], **model: Any) -> "OccupancyGrid":
        """A grid from :meth:`to_arrays`; ``model`` (l_occ, l_free, clamp) overrides the stored one
        (the stored log-odds are then clamped into the new interval).

        Raises
        ------
        KeyError
            An array is missing.
        ValueError
            The arrays do not fit together.
        """
        l_occ, l_free, l_min, l_max = (float(x) for x in np.asarray(arrays["model"], dtype=float).reshape(4))
        grid = cls(arrays["lower"], arrays["upper"], float(arrays["voxel"]),
                   l_occ=model.get("l_occ", l_occ), l_free=model.get("l_free", l_free),
                   clamp=model.get("clamp", (l_min, l_max)))
        index = np.asarray(arrays["index"], dtype=np.int64).reshape(-1)
        values = np.asarray(arrays["logodds"], dtype=np.float32).reshape(-1)
        size = grid._flat.size
        if index.size != values.size or (index.size and (index.min() < 0 or index.max() >= size)):
            raise ValueError(f"the stored voxels do not fit a grid of {grid.shape}")
        if not np.isfinite(values).all():
            raise ValueError("the stored log-odds are not all finite")
        grid._flat[index] = np.clip(values, grid.l_min, grid.l_max)
        grid._occupied_index = np.flatnonzero(grid._flat > 0)
        grid.occupied_count = int(grid._occupied_index.size)
        grid.free_count = int((grid._flat < 0).sum())
        return grid

    def to_npz(self, path: str) -> None:
        """Write :meth:`to_arrays` to an ``.npz`` file."""
        np.savez(path, **self.to_arrays())

    @classmethod
    def from_npz(cls, path: str, **model: Any) -> "OccupancyGrid":
        """Read a grid written by :meth:`to_npz`."""
        with np.load(path, allow_pickle=False) as data:
            return cls.from_arrays({k: data[k] for k in data.files}, **model)

    def view(self) -> "OccupancyView":
        """A snapshot for a wire: a read-only copy of the log-odds, with where the grid lies."""
        values = self.logodds.copy()
        values.flags.writeable = False
        return OccupancyView(values, tuple(float(x) for x in self.lower), self.voxel)  # type: ignore[arg-type]

    def same_geometry(self, other: "OccupancyGrid") -> bool:
        """Same bounds (as asked) and voxel size."""
        return (self.voxel == other.voxel and np.array_equal(self.lower, other.lower)
                and np.array_equal(self.requested_upper, other.requested_upper))

    def __repr__(self) -> str:
        return (f"OccupancyGrid({' x '.join(map(str, self.shape))} voxels of {self.voxel:g} m from "
                f"{self.lower.tolist()}, {self.occupied_count} occupied, {self.free_count} free)")


@dataclass(frozen=True, eq=False)
class OccupancyView:
    """An occupancy grid's log-odds at one moment, as a value on a wire (:meth:`OccupancyGrid.view`).

    ``logodds`` is a read-only float32 array (x, y, z), 0 where unknown; voxel ``(i, j, k)`` has its
    centre at ``lower + (i + 0.5, j + 0.5, k + 0.5) * voxel``.  ``np.asarray(view)`` is the array.
    Compared by identity (``eq=False``): the engine's change detection then costs nothing, where
    comparing two arrays of a million voxels would take a good part of a tick.  For
    ``flowgraph studio``, its preview is the occupied voxels as points.
    """

    logodds: np.ndarray
    lower: tuple[float, float, float]
    voxel: float

    @property
    def shape(self) -> tuple[int, ...]:
        return self.logodds.shape

    @property
    def dtype(self) -> np.dtype:
        return self.logodds.dtype

    def __array__(self, dtype: Any = None, copy: bool | None = None) -> np.ndarray:
        if dtype is not None and np.dtype(dtype) != self.logodds.dtype:
            return self.logodds.astype(dtype)
        return self.logodds.copy() if copy else self.logodds

    def probability(self) -> np.ndarray:
        """p = 1 - 1 / (1 + exp(l)) per voxel (float32)."""
        return (1.0 / (1.0 + np.exp(-self.logodds.astype(np.float64)))).astype(np.float32)

    def occupied(self, threshold: float = 0.5) -> np.ndarray:
        """Centres (K, 3) of the voxels with p > threshold."""
        limit = 0.0 if threshold == 0.5 else logit(_probability(threshold))
        ijk = np.argwhere(self.logodds > limit)
        return np.asarray(self.lower) + (ijk + 0.5) * self.voxel

    def flowgraph_preview(self) -> dict[str, Any]:
        """The occupied voxels' centres as points (at most 20,000, thinned evenly), metres, base frame."""
        pts = self.occupied()
        if len(pts) > 20_000:
            pts = pts[:: -(-len(pts) // 20_000)]
        return {"points": pts.tolist(), "value_name": None, "units": ""}

    def __repr__(self) -> str:
        occupied = int((self.logodds > 0).sum())
        return f"OccupancyView({' x '.join(map(str, self.shape))} voxels of {self.voxel:g} m, {occupied} occupied)"


def _sorted_unique(a: np.ndarray) -> np.ndarray:
    """np.unique of an int array by a sort (numpy 2's hashing np.unique is many times slower on these keys)."""
    s = np.sort(a)
    if s.size:
        keep = np.ones(s.size, dtype=bool)
        keep[1:] = s[1:] != s[:-1]
        s = s[keep]
    return s


def _probability(p: float) -> float:
    p = float(p)
    if not 0.0 < p < 1.0:
        raise ValueError(f"threshold: expected a probability strictly between 0 and 1, got {p!r}")
    return p


def _clamp_pair(clamp: Sequence[float]) -> tuple[float, float]:
    try:
        l_min, l_max = (float(x) for x in clamp)
    except (TypeError, ValueError):
        raise ValueError(f"clamp: expected [l_min, l_max], got {clamp!r}") from None
    if not (math.isfinite(l_min) and math.isfinite(l_max) and l_min < 0 < l_max):
        raise ValueError(f"clamp: expected finite l_min < 0 < l_max, got [{l_min:g}, {l_max:g}]")
    return l_min, l_max


def _rays(origins: Any, directions: Any, distances: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Origins (n, 3), directions (n, 3) and distances (n,) as float arrays, broadcast to one n."""
    try:
        o = np.asarray(origins, dtype=float)
        d = np.asarray(directions, dtype=float)
        r = np.asarray(distances, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"rays: expected numbers ({exc})") from None
    for name, a in (("origins", o), ("directions", d)):
        if a.ndim not in (1, 2) or a.shape[-1] != 3:
            raise ValueError(f"{name}: expected shape (n, 3) or (3,), got {a.shape}")
    if r.ndim > 1:
        raise ValueError(f"distances: expected shape (n,) or one number, got {r.shape}")
    o, d = o.reshape(-1, 3), d.reshape(-1, 3)
    r = r.reshape(-1)
    n = max(len(o), len(d), len(r))
    for name, a in (("origins", o), ("directions", d), ("distances", r)):
        if len(a) not in (1, n):
            raise ValueError(f"{name}: {len(a)} rows where the others have {n}")
    return (np.broadcast_to(o, (n, 3)), np.broadcast_to(d, (n, 3)), np.broadcast_to(r, (n,)))
