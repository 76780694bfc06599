"""The recorded run a calibration reads: a CSV log of motor positions and measured poses.

Design
------
One header line, then one row per recorded pose; the columns are found by name, in any order
(others, e.g. a temperature, are ignored):

* ``time`` (s, optional);
* the commands, one column per tendon from 0: ``steps0, steps1, ...`` (whole motor steps from the
  motors' zero, positive paying tendon out: ``actuator.winder``'s convention) or ``dL0, dL1, ...``
  (tendon length changes, m);
* the measured pose, in the robot's base frame: ``yaw, pitch`` (deg: alpha toward tendon 0 (+x),
  beta toward +y; :mod:`flowgraph_nodes.robot.model`) and/or the end effector's ``x, y, z`` (m).

A UTF-8 byte-order mark and blank lines are skipped.  Every error names the file and line, and for a
bad cell its column (number and name): ``log.csv:7: column 5 (pitch): 'n/a' is not a number``; so
does a missing column (the header's line) or a row of the wrong length.  :func:`write_log` writes
the same format (``core.csv_write``'s style: plain CSV, numbers with 9 significant digits), which
:mod:`flowgraph_nodes.calibrate.synthetic` uses.
"""
from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from flowgraph.atomic import atomic_path

__all__ = ["CalibrationLog", "read_log", "write_log", "ANGLE_COLUMNS", "POSITION_COLUMNS"]

ANGLE_COLUMNS = ("yaw", "pitch")
POSITION_COLUMNS = ("x", "y", "z")


@dataclass(frozen=True)
class CalibrationLog:
    """A log's rows: commands (m x t, steps or metres), measured angles (m x 2, deg) and/or positions (m x 3, m)."""

    path: str
    kind: str                          # "steps" or "dL"
    commands: np.ndarray
    angles: np.ndarray | None = None
    positions: np.ndarray | None = None
    time: np.ndarray | None = None
    lines: np.ndarray | None = None    # the file line of each row (for messages)

    @property
    def rows(self) -> int:
        return len(self.commands)

    @property
    def tendons(self) -> int:
        return self.commands.shape[1]

    @property
    def channels(self) -> tuple[str, ...]:
        """The measured pose channels, of ``x, y, z, yaw, pitch``."""
        return (POSITION_COLUMNS if self.positions is not None else ()) + \
            (ANGLE_COLUMNS if self.angles is not None else ())

    def measured(self) -> np.ndarray:
        """(m, c): the measured channels side by side, positions in mm and angles in deg."""
        parts = []
        if self.positions is not None:
            parts.append(self.positions * 1e3)
        if self.angles is not None:
            parts.append(self.angles)
        return np.hstack(parts)


def _numbered(header: list[str], prefix: str) -> list[int]:
    """Column indices of ``prefix0, prefix1, ...`` in order (an empty list: none)."""
    found = {}
    for j, name in enumerate(header):
        rest = name[len(prefix):]
        if name.startswith(prefix) and rest.isdigit():
            found[int(rest)] = j
    return [found[k] for k in sorted(found)] if sorted(found) == list(range(len(found))) else [-1]


def _columns(header: list[str], name: str, line: int) -> dict[str, Any]:
    """Where each kind of column is; ValueError naming the file and the header's line."""
    seen = {}
    for j, h in enumerate(header):
        if h in seen:
            raise ValueError(f"{name}:{line}: column {j + 1} ({h}) repeats column {seen[h] + 1}")
        seen[h] = j
    steps, dls = _numbered(header, "steps"), _numbered(header, "dL")
    for cols, prefix in ((steps, "steps"), (dls, "dL")):
        if cols == [-1]:
            raise ValueError(f"{name}:{line}: the {prefix} columns must be numbered from 0 without gaps "
                             f"({prefix}0, {prefix}1, ...)")
    if steps and dls:
        raise ValueError(f"{name}:{line}: give the commands as steps0.. or as dL0.., not both")
    if not steps and not dls:
        raise ValueError(f"{name}:{line}: no command columns: expected steps0, steps1, ... (motor steps) or "
                         f"dL0, dL1, ... (m); the header has {', '.join(header) or 'nothing'}")
    groups = {}
    for cols in (ANGLE_COLUMNS, POSITION_COLUMNS):
        have = [c for c in cols if c in seen]
        if have and len(have) < len(cols):
            missing = [c for c in cols if c not in seen]
            raise ValueError(f"{name}:{line}: column {', '.join(missing)} missing (the pose gives "
                             f"{', '.join(cols)} together)")
        groups[cols] = [seen[c] for c in cols] if have else None
    if groups[ANGLE_COLUMNS] is None and groups[POSITION_COLUMNS] is None:
        raise ValueError(f"{name}:{line}: no measured pose: expected yaw, pitch (deg) and/or x, y, z (m)")
    return {"kind": "steps" if steps else "dL", "commands": steps or dls, "angles": groups[ANGLE_COLUMNS],
            "positions": groups[POSITION_COLUMNS], "time": seen.get("time")}


def _cell(row: list[str], j: int, header: list[str], name: str, line: int, whole: bool = False) -> float:
    text = row[j].strip()
    where = f"{name}:{line}: column {j + 1} ({header[j]})"
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{where}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"{where}: {text!r} is not a finite number")
    if whole and not v.is_integer():
        raise ValueError(f"{where}: {text!r} is not a whole number of steps")
    return v


def read_log(path: str | os.PathLike[str]) -> CalibrationLog:
    """Read a calibration log (module docstring).

    Raises
    ------
    FileNotFoundError
        No such file (the message names it).
    ValueError
        ``FILE:LINE: ...`` for a bad header, a row of the wrong length or a cell that is not a finite
        number (``column N (name)``), and for a file with no rows.
    """
    name = os.fspath(path)
    if not os.path.exists(name):
        raise FileNotFoundError(f"calibration log not found: {name}")
    if os.path.isdir(name):
        raise ValueError(f"{name}: is a folder, not a CSV file")
    header: list[str] | None = None
    cols: dict[str, Any] = {}
    values: list[list[float]] = []
    lines: list[int] = []
    with open(name, newline="", encoding="utf-8-sig") as fh:
        reader = csv.reader(fh)
        try:
            for row in reader:
                line = reader.line_num
                if not any(cell.strip() for cell in row):
                    continue
                if header is None:
                    header = [c.strip() for c in row]
                    cols = _columns(header, name, line)
                    wanted = ([cols["time"]] if cols["time"] is not None else []) + cols["commands"] \
                        + (cols["angles"] or []) + (cols["positions"] or [])
                    continue
                if len(row) != len(header):
                    raise ValueError(f"{name}:{line}: {len(row)} columns, the header has {len(header)}")
                whole = set(cols["commands"]) if cols["kind"] == "steps" else set()
                values.append([_cell(row, j, header, name, line, j in whole) for j in wanted])
                lines.append(line)
        except UnicodeDecodeError as exc:
            raise ValueError(f"{name}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
        except csv.Error as exc:
            raise ValueError(f"{name}:{reader.line_num}: {exc}") from None
    if header is None:
        raise ValueError(f"{name}: empty; expected a header (time, steps0.., yaw, pitch and/or x, y, z) and rows")
    if not values:
        raise ValueError(f"{name}: a header but no rows")
    a = np.array(values)
    k = 0
    time = None
    if cols["time"] is not None:
        time, k = a[:, 0], 1
    t = len(cols["commands"])
    commands, k = a[:, k:k + t], k + t
    angles = positions = None
    if cols["angles"] is not None:
        angles, k = a[:, k:k + 2], k + 2
    if cols["positions"] is not None:
        positions = a[:, k:k + 3]
    out = CalibrationLog(path=name, kind=cols["kind"], commands=commands, angles=angles, positions=positions,
                         time=time, lines=np.array(lines))
    for arr in (commands, angles, positions, time, out.lines):
        if arr is not None:
            arr.flags.writeable = False
    return out


def write_log(path: str | os.PathLike[str], commands: Any, *, kind: str = "steps", angles: Any = None,
              positions: Any = None, time: Any = None) -> str:
    """Write a log readable by :func:`read_log` (folders created; written whole, then renamed); its path."""
    u = np.asarray(commands, float)
    m, t = u.shape
    header = (["time"] if time is not None else []) + [f"{'steps' if kind == 'steps' else 'dL'}{i}" for i in range(t)]
    blocks: list[np.ndarray] = ([np.asarray(time, float).reshape(m, 1)] if time is not None else []) + [u]
    if angles is not None:
        header += list(ANGLE_COLUMNS)
        blocks.append(np.asarray(angles, float).reshape(m, 2))
    if positions is not None:
        header += list(POSITION_COLUMNS)
        blocks.append(np.asarray(positions, float).reshape(m, 3))
    table = np.hstack(blocks)
    target = os.path.abspath(os.fspath(path))
    with atomic_path(target) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        ncmd = 1 if time is not None else 0
        for r in table:
            cells = [f"{v:.9g}" for v in r]
            if kind == "steps":
                cells[ncmd:ncmd + t] = [str(int(round(v))) for v in r[ncmd:ncmd + t]]
            w.writerow(cells)
    return target
