"""Goal nodes that combine families: ``goals.from_structure`` (every goal of a Structure, with per-group
overrides) and ``goals.merge`` (several goal wires into one list).

Physical goals follow K2Engineering: a cable or bar of axial stiffness EA and rest length L0 is a
spring ``k = EA / L0``, force ``k (L - L0)`` in newtons, stress force / A.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from flowgraph.node import Input, Node, Output, Param, node

from ..structure.model import Structure
from .goal import Goal, flatten_goals
from .goals.anchor import Anchor
from .goals.members import Members

__all__ = ["from_structure", "Merge"]


#: override property -> the _MemberProperties field it sets
_OVERRIDE_KEYS = {"EA": "EA", "prestrain": "prestrain", "rest_length": "rest", "area": "area", "active": "active",
                  "tension_only": "tension"}


@node("goals.from_structure", outputs={
    "goals": Output(type=list[Goal], doc="[members, anchors]: wire into solver.relax goals"),
    "members": Output(type=Goal, doc="all members, in the structure's member order"),
    "anchors": Output(type=Goal, doc="the fixed nodes (may be empty)"),
    "points": Output(type=np.ndarray, unit="m", doc="the structure's node positions"),
})
def from_structure(structure: Structure = Input(doc="the structure to simulate"),
                   overrides: dict = Input({}, type=dict,
                                           doc="per group (or kind or class): {EA, prestrain, rest_length, area, "
                                               "active, tension_only}, e.g. {saddle: {EA: 10, prestrain: 0.05}}"),
                   EA: float = Input(math.nan, unit="N", doc="axial stiffness for members the structure gives none"),
                   anchor_strength: float = Input(math.inf, unit="N/m",
                                                  doc="support stiffness of fixed nodes (inf: exact)")) -> dict[str, Any]:
    """All goals of a Structure: cables and tendons as tension-only cables, struts as bars, fixed nodes as anchors.

    Members keep the structure's order (so the solver's lengths, forces and
    strains line up with ``structure.members``), the structure's rest lengths
    (NaN: current length / (1 + prestrain)) and EA.  ``overrides`` changes
    properties per group, kind or symmetry class (the most specific wins:
    class over group over kind); ``active: false`` keeps a member in the
    reports but without stiffness (e.g. tendons driven by ``goals.tendon``).
    """
    if not isinstance(structure, Structure):
        raise ValueError(f"input 'structure': expected a Structure, got {type(structure).__name__}")
    props = _MemberProperties.of(structure)
    props.override(structure, overrides)
    rest, k = props.rest_and_stiffness(structure, EA)
    members = Members(structure.members, np.where(props.tension, 0.0, rest), rest, k, rest=rest, area=props.area,
                      kind="structure", labels=structure.member_names(), kinds=structure.kinds)
    fixed = np.flatnonzero(structure.fixed)
    anchors = Anchor(fixed, structure.positions[fixed], anchor_strength)
    return {"goals": [members, anchors], "members": members, "anchors": anchors,
            "points": np.array(structure.positions)}


@dataclass
class _MemberProperties:
    """Per-member properties of a Structure as goals.from_structure builds them, with its overrides."""

    EA: np.ndarray
    rest: np.ndarray
    area: np.ndarray
    prestrain: np.ndarray
    force_prestrain: np.ndarray
    active: np.ndarray
    tension: np.ndarray

    @classmethod
    def of(cls, structure: Structure) -> "_MemberProperties":
        b = structure.member_count
        return cls(EA=structure.EA.copy(), rest=structure.rest_lengths.copy(), area=np.full(b, np.nan),
                   prestrain=np.zeros(b), force_prestrain=np.zeros(b, bool), active=np.ones(b, bool),
                   tension=np.array([k != "strut" for k in structure.kinds]))

    def override(self, structure: Structure, overrides: Any) -> None:
        """Apply per kind, then group, then class (the most specific wins: applied last)."""
        if not isinstance(overrides, Mapping):
            raise ValueError(f"input 'overrides': expected a mapping of group to properties, got {type(overrides).__name__}")
        levels = (np.array(structure.kinds), np.array(structure.groups), np.array(structure.classes))
        for level in levels:
            for key, props in overrides.items():
                sel = level == str(key)
                if sel.any():
                    self._set(key, props, sel)
        known = set().union(*(set(level) for level in levels))
        unknown = [k for k in overrides if str(k) not in known]
        if unknown:
            raise ValueError(f"input 'overrides': no group, kind or class named {unknown[0]!r} "
                             f"(has: {', '.join(sorted(known))})")

    def _set(self, key: Any, props: Any, sel: np.ndarray) -> None:
        if not isinstance(props, Mapping):
            raise ValueError(f"input 'overrides': {key}: expected a mapping of properties, got {props!r}")
        for prop, val in props.items():
            if prop not in _OVERRIDE_KEYS:
                raise ValueError(f"input 'overrides': {key}: unknown property {prop!r} (known: {', '.join(_OVERRIDE_KEYS)})")
            if prop == "prestrain":
                self.force_prestrain[sel] = True
            field_name = _OVERRIDE_KEYS[prop]
            getattr(self, field_name)[sel] = bool(val) if field_name in ("active", "tension") else float(val)

    def rest_and_stiffness(self, structure: Structure, EA: float) -> tuple[np.ndarray, np.ndarray]:
        """Rest lengths (NaN or prestrained: current length / (1 + prestrain)) and stiffness EA / L0 (inactive: 0)."""
        if np.any(self.prestrain <= -1):
            raise ValueError("input 'overrides': prestrain must be > -1")
        L = structure.lengths()
        rest = np.where(np.isnan(self.rest) | self.force_prestrain, L / (1.0 + self.prestrain), self.rest)
        ea = np.where(np.isnan(self.EA), EA, self.EA)
        if np.any(np.isnan(ea) & self.active):
            g = sorted({structure.groups[i] for i in np.flatnonzero(np.isnan(ea) & self.active)})
            raise ValueError(f"input 'EA': members of group {', '.join(g)} have no EA: set it in the structure, "
                             "in 'overrides' or in 'EA'")
        if np.any(ea < 0) or np.any(rest <= 0) or np.any(~np.isfinite(rest)):
            raise ValueError("input 'overrides': EA must be >= 0 and rest lengths > 0")
        return rest, np.where(self.active, np.nan_to_num(ea) / rest, 0.0)


class Merge(Node):
    """Join several goal wires into one list for solver.relax (a port takes one wire)."""

    type_name = "goals.merge"
    count = Param(2, type=int, doc="number of goal inputs: goals1, goals2, ...")

    @classmethod
    def ports(cls, params: Mapping[str, Any]) -> tuple[dict[str, Input], dict[str, Output]]:
        count = int(params.get("count", 2))
        if count < 1:
            raise ValueError(f"count must be >= 1, got {count}")
        ins = {f"goals{i}": Input([], type=list[Goal], name=f"goals{i}", doc=f"goals ({i})")
               for i in range(1, count + 1)}
        return ins, {"goals": Output(type=list[Goal], name="goals", doc="all goals, in input order")}

    def compute(self, *groups: Any) -> list[Goal]:
        return flatten_goals(list(groups))
