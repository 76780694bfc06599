"""The configuration map: which (yaw, pitch) configurations each stiffness state has reached freely,
which were blocked by contact, and which are unexplored.

Per stiffness state (a label: ``"high"``, ``"low"``, or a pretension formatted by
:func:`state_label`), a grid of bins over yaw alpha (rows) and pitch beta (columns), in degrees,
counts the visits without contact and with contact.  A bin's state is

* ``UNEXPLORED`` (0) when it was never visited at that stiffness state;
* ``BLOCKED`` (2) when contact was reported there and the contact fraction
  ``contacts / visits`` exceeds ``blocked_fraction``.  The default 0 means *blocked wins*: one
  contact at that state makes the bin blocked, however often it was also visited freely (the
  safe reading for a robot that must not push into an obstacle).  ``blocked_fraction: 0.5``
  decides mixed bins by majority instead, which tolerates a noisy contact signal;
* ``REACHABLE`` (1) otherwise.

Bins are ``[lo + k bin, lo + (k + 1) bin)`` (the last one also holds the range's upper end);
there are ``ceil((hi - lo) / bin)`` of them, so the last may reach past ``hi`` (it then holds
only its part up to ``hi``).  A configuration outside the range (or nan) is not recorded; :meth:`ConfigurationMap.add` returns
how many were.

>>> m = ConfigurationMap(yaw_range=(-10, 10), pitch_range=(-10, 10), bin=10)
>>> m.add("high", [-5, -5, 5], [5, 5, 5], [False, True, False])
3
>>> m.states("high").tolist()        # rows yaw [-10, 0), [0, 10]; columns pitch
[[0, 2], [0, 1]]
>>> m.labels, m.states("low").tolist()
(['high'], [[0, 0], [0, 0]])
"""
from __future__ import annotations

import math
import numbers
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ["ConfigurationMap", "UNEXPLORED", "REACHABLE", "BLOCKED", "STATE_NAMES", "state_label"]

UNEXPLORED, REACHABLE, BLOCKED = 0, 1, 2
STATE_NAMES = ("unexplored", "reachable", "blocked")

#: bins per angle at most (0.01 deg over 360 deg)
MAX_BINS = 36_000


def state_label(value: Any) -> str:
    """A stiffness state as a label: text as it is (stripped), a number (a pretension) as ``format(x, 'g')``.

    >>> state_label(" high "), state_label(12.0), state_label(0.25)
    ('high', '12', '0.25')

    Raises
    ------
    ValueError
        Empty text, a bool, a non-finite number, or anything else.
    """
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if isinstance(value, str):
        text = value.strip()
        if not text:
            raise ValueError("expected a stiffness state label such as 'high' or a pretension, got ''")
        return text
    if isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)):
        x = float(value)
        if not math.isfinite(x):
            raise ValueError(f"expected a finite pretension, got {x!r}")
        return format(x, "g")
    raise ValueError(f"expected a stiffness state label (text) or a pretension (a number), got {value!r}")


class ConfigurationMap:
    """Visit counts per stiffness state over (yaw, pitch) bins; states as the module says.

    Parameters
    ----------
    yaw_range, pitch_range
        ``(lo, hi)`` in degrees.
    bin
        Bin size in degrees (both angles), or ``(yaw_bin, pitch_bin)``.
    blocked_fraction
        A bin with contacts is blocked when ``contacts / visits > blocked_fraction`` (0 <= f < 1).
    """

    def __init__(self, yaw_range: Sequence[float] = (-90.0, 90.0), pitch_range: Sequence[float] = (-90.0, 90.0),
                 bin: float | Sequence[float] = 5.0, blocked_fraction: float = 0.0) -> None:
        bins = [bin, bin] if isinstance(bin, numbers.Real) else list(bin)
        if len(bins) != 2:
            raise ValueError(f"bin: expected a size in degrees or [yaw_bin, pitch_bin], got {bin!r}")
        self.yaw_range, self.yaw_bin, n_yaw = _axis("yaw_range", yaw_range, bins[0])
        self.pitch_range, self.pitch_bin, n_pitch = _axis("pitch_range", pitch_range, bins[1])
        f = float(blocked_fraction)
        if not 0.0 <= f < 1.0:
            raise ValueError(f"blocked_fraction: expected 0 <= fraction < 1, got {blocked_fraction!r}")
        self.blocked_fraction = f
        self.shape = (n_yaw, n_pitch)
        self.counts: dict[str, np.ndarray] = {}     # label -> (n_yaw, n_pitch, 2) int64: [free visits, contacts]
        self.version: dict[str, int] = {}           # label -> +1 per add that recorded something

    @property
    def labels(self) -> list[str]:
        """The stiffness states seen, in the order of their first visit."""
        return list(self.counts)

    @property
    def yaw_edges(self) -> np.ndarray:
        return self.yaw_range[0] + self.yaw_bin * np.arange(self.shape[0] + 1)

    @property
    def pitch_edges(self) -> np.ndarray:
        return self.pitch_range[0] + self.pitch_bin * np.arange(self.shape[1] + 1)

    def bin_of(self, yaw: Any, pitch: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bin rows and columns of configurations, and which lie in the map (the others' bins are -1)."""
        a = np.atleast_1d(np.asarray(yaw, dtype=float))
        b = np.atleast_1d(np.asarray(pitch, dtype=float))
        a, b = np.broadcast_arrays(a, b)
        i = _bin(a, self.yaw_range[0], self.yaw_bin, self.shape[0], self.yaw_range[1])
        j = _bin(b, self.pitch_range[0], self.pitch_bin, self.shape[1], self.pitch_range[1])
        inside = (i >= 0) & (j >= 0)
        return np.where(inside, i, -1), np.where(inside, j, -1), inside

    def add(self, state: Any, yaw: Any, pitch: Any, contact: Any) -> int:
        """Record visits at one stiffness state (numbers or arrays that broadcast); return how many were in range.

        Raises
        ------
        ValueError
            ``state`` is not a label (:func:`state_label`), or the shapes do not broadcast.
        """
        label = state_label(state)
        try:
            a, b, c = np.broadcast_arrays(np.atleast_1d(np.asarray(yaw, dtype=float)),
                                          np.atleast_1d(np.asarray(pitch, dtype=float)),
                                          np.atleast_1d(np.asarray(contact, dtype=bool)))
        except ValueError:
            raise ValueError(f"yaw, pitch and contact do not broadcast: shapes {np.shape(yaw)}, "
                             f"{np.shape(pitch)}, {np.shape(contact)}") from None
        i, j, inside = self.bin_of(a.ravel(), b.ravel())
        counts = self.counts.get(label)
        if counts is None:
            counts = self.counts[label] = np.zeros(self.shape + (2,), dtype=np.int64)
            self.version[label] = 0
        n = int(inside.sum())
        if n:
            np.add.at(counts, (i[inside], j[inside], c.ravel()[inside].astype(np.int64)), 1)
            self.version[label] += 1
        return n

    def states(self, state: Any) -> np.ndarray:
        """UNEXPLORED / REACHABLE / BLOCKED per bin (int8, rows yaw, columns pitch); all unexplored for a state never seen."""
        counts = self.counts.get(state_label(state))
        if counts is None:
            return np.zeros(self.shape, dtype=np.int8)
        free, contact = counts[..., 0], counts[..., 1]
        visits = free + contact
        out = np.where(visits > 0, REACHABLE, UNEXPLORED).astype(np.int8)
        blocked = (contact > 0) & (contact > self.blocked_fraction * visits)
        out[blocked] = BLOCKED
        return out

    def summary(self) -> dict[str, dict[str, int]]:
        """Per state, the number of bins reachable, blocked and unexplored."""
        out = {}
        for label in self.counts:
            s = self.states(label)
            out[label] = {name: int((s == k).sum()) for k, name in enumerate(STATE_NAMES)}
        return out

    def same_grid(self, other: "ConfigurationMap") -> bool:
        return (self.yaw_range == other.yaw_range and self.pitch_range == other.pitch_range
                and self.yaw_bin == other.yaw_bin and self.pitch_bin == other.pitch_bin)

    # -- files -------------------------------------------------------------------------------
    def to_arrays(self) -> dict[str, np.ndarray]:
        """The map as plain arrays (labels as a unicode array: no pickle), for ``np.savez``."""
        labels = self.labels
        counts = (np.stack([self.counts[k] for k in labels]) if labels
                  else np.zeros((0,) + self.shape + (2,), dtype=np.int64))
        return {"grid": np.array([*self.yaw_range, self.yaw_bin, *self.pitch_range, self.pitch_bin]),
                "blocked_fraction": np.array(self.blocked_fraction),
                "labels": np.array(labels, dtype=str), "counts": counts}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, Any], blocked_fraction: float | None = None) -> "ConfigurationMap":
        """A map from :meth:`to_arrays` (``blocked_fraction`` overrides the stored one).

        Raises
        ------
        KeyError
            An array is missing.
        ValueError
            The arrays do not fit together.
        """
        y0, y1, yb, p0, p1, pb = (float(x) for x in np.asarray(arrays["grid"], dtype=float).reshape(6))
        stored = float(arrays["blocked_fraction"])
        m = cls((y0, y1), (p0, p1), (yb, pb), stored if blocked_fraction is None else blocked_fraction)
        labels = [str(x) for x in np.asarray(arrays["labels"]).reshape(-1)]
        counts = np.asarray(arrays["counts"])
        if counts.shape != (len(labels),) + m.shape + (2,) or counts.dtype.kind not in "iu":
            raise ValueError(f"the stored counts have shape {counts.shape} where {len(labels)} states of "
                             f"{m.shape[0]} x {m.shape[1]} bins need {(len(labels),) + m.shape + (2,)}")
        if (counts < 0).any():
            raise ValueError("the stored counts are not all >= 0")
        for label, c in zip(labels, counts):
            m.counts[label] = c.astype(np.int64)
            m.version[label] = 0
        return m

    def to_npz(self, path: str) -> None:
        """Write :meth:`to_arrays` to an ``.npz`` file."""
        np.savez(path, **self.to_arrays())

    @classmethod
    def from_npz(cls, path: str, blocked_fraction: float | None = None) -> "ConfigurationMap":
        """Read a map written by :meth:`to_npz`."""
        with np.load(path, allow_pickle=False) as data:
            return cls.from_arrays({k: data[k] for k in data.files}, blocked_fraction)

    def __repr__(self) -> str:
        return (f"ConfigurationMap(yaw {self.yaw_range}, pitch {self.pitch_range}, "
                f"{self.shape[0]} x {self.shape[1]} bins, states {self.labels})")


def _axis(name: str, span: Sequence[float], size: Any) -> tuple[tuple[float, float], float, int]:
    try:
        lo, hi = (float(x) for x in span)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected [lo, hi] in degrees, got {span!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"{name}: expected finite lo < hi in degrees, got [{lo:g}, {hi:g}]")
    try:
        size = float(size)
    except (TypeError, ValueError):
        raise ValueError(f"bin: expected a size in degrees, got {size!r}") from None
    if not (math.isfinite(size) and size > 0):
        raise ValueError(f"bin: expected a positive size in degrees, got {size!r}")
    n = int(math.ceil((hi - lo) / size - 1e-9))
    if n > MAX_BINS:
        raise ValueError(f"bin: {size:g} deg over {name} [{lo:g}, {hi:g}] gives {n} bins (at most {MAX_BINS})")
    return (lo, hi), size, max(n, 1)


def _bin(x: np.ndarray, lo: float, size: float, n: int, hi: float) -> np.ndarray:
    """Bin of each value, -1 outside [lo, hi] or nan."""
    with np.errstate(invalid="ignore"):
        k = np.floor((x - lo) / size)
        k = np.where(x == hi, n - 1, k)                 # the range's upper end is in the last bin
        ok = np.isfinite(k) & (x >= lo) & (x <= hi) & (k < n)
    out = np.full(x.shape, -1, dtype=np.int64)
    out[ok] = k[ok].astype(np.int64)
    return out
