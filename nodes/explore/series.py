"""The exploration's time series: one row per recorded tick (t0, t1, ..., tn, as in the paper).

A row holds the time, the sensor's pose (origin and unit direction, base frame, from the forward
model of the measured motor positions), the IR distance, the temperature, the stiffness state, the
configuration (yaw, pitch), the contact flag and whether the row updated the maps (``used``: false
for a stale or missing reading).  Appending is a tuple on a list (a few microseconds a tick); the
arrays are built when asked for (at a save, for the figure).

>>> s = TimeSeries()
>>> s.append(0.02, [0, 0, 0.15], [0, 0, 1], 0.3, 24.5, "high", 1.0, 2.0, False, True)
>>> s.append(0.04, [0, 0, 0.15], [0, 0, 1], float("nan"), 24.5, "low", 1.0, 2.0, True, False)
>>> len(s), s.column("distance").tolist(), s.states().tolist()
(2, [0.3, nan], ['high', 'low'])
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ["TimeSeries", "COLUMNS"]

#: the numeric columns of a row, in order (the stiffness state is kept apart, as an index into the labels)
COLUMNS = ("t", "ox", "oy", "oz", "dx", "dy", "dz", "distance", "temperature", "yaw", "pitch", "contact", "used")


class TimeSeries:
    """Rows appended per tick; :meth:`to_arrays` / :meth:`from_arrays` for the map file."""

    def __init__(self) -> None:
        self._rows: list[tuple[float, ...]] = []
        self._state_index: list[int] = []
        self.labels: list[str] = []
        self._label_index: dict[str, int] = {}
        self._cache: tuple[int, np.ndarray] | None = None
        self.used = 0                     # rows that updated the maps

    def __len__(self) -> int:
        return len(self._rows)

    def append(self, t: float, origin: Sequence[float], direction: Sequence[float], distance: float,
               temperature: float, state: str, yaw: float, pitch: float, contact: bool, used: bool) -> None:
        """Add one row (``state`` is a label, see :func:`.configmap.state_label`)."""
        k = self._label_index.get(state)
        if k is None:
            k = self._label_index[state] = len(self.labels)
            self.labels.append(state)
        self._rows.append((float(t), float(origin[0]), float(origin[1]), float(origin[2]),
                           float(direction[0]), float(direction[1]), float(direction[2]),
                           float(distance), float(temperature), float(yaw), float(pitch),
                           float(bool(contact)), float(bool(used))))
        self._state_index.append(k)
        self.used += bool(used)

    def values(self) -> np.ndarray:
        """The rows as a (rows, len(COLUMNS)) float array (cached until the next append; read-only)."""
        if self._cache is None or self._cache[0] != len(self._rows):
            a = np.array(self._rows, dtype=float).reshape(-1, len(COLUMNS))
            a.flags.writeable = False
            self._cache = (len(self._rows), a)
        return self._cache[1]

    def column(self, name: str) -> np.ndarray:
        """One column by its name in :data:`COLUMNS`."""
        return self.values()[:, COLUMNS.index(name)]

    def states(self) -> np.ndarray:
        """The stiffness state of each row, as labels."""
        labels = np.array(self.labels, dtype=str)
        return labels[np.array(self._state_index, dtype=np.int64)] if self._rows else np.array([], dtype=str)

    def path(self) -> np.ndarray:
        """The sensor's positions (K, 3) of the rows with a finite origin, in order."""
        v = self.values()
        p = v[:, 1:4]
        return p[np.isfinite(p).all(1)]

    @property
    def last_time(self) -> float:
        return self._rows[-1][0] if self._rows else 0.0

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {"columns": np.array(COLUMNS, dtype=str), "values": np.array(self.values()),
                "state": np.array(self._state_index, dtype=np.int64), "labels": np.array(self.labels, dtype=str)}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, Any]) -> "TimeSeries":
        """A series from :meth:`to_arrays`.

        Raises
        ------
        KeyError
            An array is missing.
        ValueError
            Other columns, or arrays that do not fit together.
        """
        columns = tuple(str(c) for c in np.asarray(arrays["columns"]).reshape(-1))
        if columns != COLUMNS:
            raise ValueError(f"the stored series has the columns {list(columns)}, not {list(COLUMNS)}")
        values = np.asarray(arrays["values"], dtype=float).reshape(-1, len(COLUMNS))
        state = np.asarray(arrays["state"], dtype=np.int64).reshape(-1)
        labels = [str(x) for x in np.asarray(arrays["labels"]).reshape(-1)]
        if len(state) != len(values) or (state.size and (state.min() < 0 or state.max() >= len(labels))):
            raise ValueError(f"the stored series has {len(values)} rows but {len(state)} states of {len(labels)} labels")
        s = cls()
        s.labels = labels
        s._label_index = {k: i for i, k in enumerate(labels)}
        s._rows = [tuple(row) for row in values.tolist()]
        s._state_index = state.tolist()
        s.used = int((values[:, COLUMNS.index("used")] != 0).sum())
        return s
