"""The subpackage's nodes: ``structure.*``, ``tensegrity.*`` and ``formfinding.*``.

Design: thin wrappers.  Each node turns its params and inputs into one call
of the function that does the work (:mod:`.model`, :mod:`.mesh`,
:mod:`.tensegrity`, :mod:`.force_density`, :mod:`.adaptive`,
:mod:`.stability`) and its result into outputs; nothing here computes
physics.  Generators build their structure in ``setup``, so bad params fail
at load.  File paths are relative to the graph file's folder.  Type names
and ports are the graphs' interface: they do not change.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from flowgraph.node import Input, Node, Output, Param, node

from .adaptive import adaptive_force_density
from .force_density import solve_force_density
from .mesh import MESH_FORMATS
from .model import Structure, load_json
from .spine_design import STRUT_PATTERNS
from .stability import StabilityReport, stability
from .tensegrity import CABLE_EA, STRUT_EA, prism, spine

__all__ = ["info", "Save", "Load", "ExportMesh", "SpineNode", "PrismNode", "ForceDensityNode",
           "AdaptiveForceDensityNode", "StabilityNode"]


# ------------------------------------------------------------------ structure.*
@node("structure.info", outputs={"summary": Output(type=str), "nodes": Output(type=int),
                                 "members": Output(type=int), "counts": Output(type=dict)})
def info(structure: Structure = Input(doc="any structure")) -> dict[str, Any]:
    """Node and member counts per group, and a readable summary."""
    counts = structure.counts()
    return {"summary": structure.summary(), "nodes": counts["nodes"], "members": counts["members"],
            "counts": counts}


class Save(Node):
    """Write a structure as JSON whenever it changes (atomically); outputs the absolute path."""

    type_name = "structure.save"
    path = Param(type=str, doc="file to write, .json (relative to the graph file)")
    structure = Input(type=Structure, doc="the structure to save")
    file = Output(type=str, doc="absolute path of the file written")

    def compute(self, structure: Structure) -> str:
        return str(structure.save_json(os.path.join(self.base_dir, os.path.expanduser(self.params["path"]))))


class Load(Node):
    """Read a structure from a JSON file written by ``structure.save``."""

    type_name = "structure.load"
    path = Param(type=str, doc="file to read (relative to the graph file)")
    structure = Output(type=Structure)

    def compute(self) -> Structure:
        return load_json(os.path.join(self.base_dir, os.path.expanduser(self.params["path"])))


class ExportMesh(Node):
    """Write a viewable mesh of a structure: .stl, .obj, .ply or .glb (from the path's suffix)."""

    type_name = "structure.export_mesh"
    path = Param(type=str, doc="file to write; its suffix picks the format")
    strut_radius = Param(0.0, type=float, unit="m", doc="strut cylinder radius (0: 2 % of the median member length)")
    cable_radius = Param(0.0, type=float, unit="m", doc="cable tube radius (0: 0.6 % of the median member length)")
    plates = Param(True, type=bool, doc="draw the structure's plates")
    structure = Input(type=Structure, doc="the structure to draw")
    file = Output(type=str, doc="absolute path of the file written")

    def setup(self) -> None:
        fmt = Path(self.params["path"]).suffix.lower().lstrip(".")
        if fmt not in MESH_FORMATS:
            raise ValueError(f"unsupported mesh format {fmt!r} (use {', '.join(MESH_FORMATS)})")
        for p in ("strut_radius", "cable_radius"):
            if self.params[p] < 0:
                raise ValueError(f"{p} must be >= 0, got {self.params[p]}")

    def compute(self, structure: Structure) -> str:
        p = self.params
        path = os.path.join(self.base_dir, os.path.expanduser(p["path"]))
        return str(structure.export_mesh(path, strut_radius=p["strut_radius"] or None,
                                         cable_radius=p["cable_radius"] or None, plates=p["plates"]))


# ------------------------------------------------------------------ tensegrity.*
def _number(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a number or 'auto', got {value!r}")
    return float(value)


class _Generator(Node):
    """A node that builds its structure once, from its params (so bad params fail at load)."""

    built: Structure

    def compute(self) -> dict[str, Any]:
        return {"structure": self.built, "counts": self.built.counts()}


class SpineNode(_Generator):
    """The paper's multi-layer tensegrity spine (design geometry; form-find it for equilibrium)."""

    type_name = "tensegrity.spine"
    n = Param(3, type=int, doc="polygon sides (the paper: odd, >= 3; any n >= 3 is accepted)")
    m = Param(3, type=int, doc="layers: m - 1 stacked prisms (the paper: 3, 6, 9, ...; any m >= 2)")
    radius = Param(0.05, type=float, unit="m", doc="ring radius")
    layer_height = Param(0.05, type=float, unit="m", doc="height of each prism")
    overlap = Param("auto", doc="m: how far each prism's bottom ring sits below the previous top ring "
                                "('auto': the balanced design)")
    twist = Param(0.0, type=float, unit="deg", doc="design twist of each prism (0: 90 - 180/n + 60/n)")
    stagger = Param("auto", doc="rotation between consecutive prisms, in units of 360/n ('auto': balanced)")
    cable_EA = Param(CABLE_EA, type=float, unit="N", doc="axial stiffness of the cables")
    strut_EA = Param(STRUT_EA, type=float, unit="N", doc="axial stiffness of the struts")
    paper_layers = Param(False, type=bool, doc="enforce the paper's rules: m = 3p + 3 and n odd")
    struts = Param("same", type=str, choices=STRUT_PATTERNS,
                   doc="strut pattern: same (X_i0 - X_i1) or next (X_i0 - X_(i+1)1, the mirror-image layout)")
    structure = Output(type=Structure, doc="the spine")
    counts = Output(type=dict, doc="nodes, members and members per group")

    def setup(self) -> None:
        p = self.params
        # built once: the params are the only inputs, so errors show at load time
        auto = {k: None if p[k] == "auto" else _number(p[k], k) for k in ("overlap", "stagger")}
        self.built = spine(p["n"], p["m"], radius=p["radius"], layer_height=p["layer_height"], overlap=auto["overlap"],
                           twist=p["twist"] or None, stagger=auto["stagger"], cable_EA=p["cable_EA"],
                           strut_EA=p["strut_EA"], paper_layers=p["paper_layers"], struts=p["struts"])


class PrismNode(_Generator):
    """A twisted tensegrity n-prism, or a column of ``stages`` prisms sharing rings."""

    type_name = "tensegrity.prism"
    n = Param(3, type=int, doc="polygon sides, >= 3")
    stages = Param(1, type=int, doc="number of stacked prisms")
    radius = Param(0.05, type=float, unit="m", doc="ring radius")
    height = Param(0.08, type=float, unit="m", doc="height of each prism")
    twist = Param(0.0, type=float, unit="deg", doc="design twist (0: the equilibrium 90 - 180/n)")
    alternate = Param(True, type=bool, doc="alternate chirality between stages")
    cable_EA = Param(CABLE_EA, type=float, unit="N", doc="axial stiffness of the cables")
    strut_EA = Param(STRUT_EA, type=float, unit="N", doc="axial stiffness of the struts")
    structure = Output(type=Structure, doc="the prism or column")
    counts = Output(type=dict, doc="nodes, members and members per group")

    def setup(self) -> None:
        p = self.params
        self.built = prism(p["n"], p["stages"], radius=p["radius"], height=p["height"], twist=p["twist"] or None,
                           alternate=p["alternate"], cable_EA=p["cable_EA"], strut_EA=p["strut_EA"])


# ------------------------------------------------------------------ formfinding.*
def _per_member_values(structure: Structure, values: Any, what: str) -> np.ndarray:
    """Force densities from a number, a list (one per member) or a mapping by group/class."""
    b = structure.member_count
    if isinstance(values, Mapping):
        out = np.full(b, np.nan)
        known = set(structure.groups) | set(structure.classes)
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"{what}: unknown group or class {', '.join(map(repr, unknown))}; groups are "
                             + ", ".join(dict.fromkeys(structure.groups)))
        for key, v in values.items():       # groups first, classes override
            if key in structure.groups:
                out[np.array([g == key for g in structure.groups])] = float(v)
        for key, v in values.items():
            if key in structure.classes and key not in structure.groups:
                out[np.array([c == key for c in structure.classes])] = float(v)
        if np.isnan(out).any():
            missing = sorted({g for g, x in zip(structure.groups, out) if np.isnan(x)})
            raise ValueError(f"{what}: no value for group(s) {', '.join(missing)}")
        return out
    arr = np.asarray(values, float)
    if arr.ndim == 0:
        return np.full(b, float(arr))
    if arr.shape != (b,):
        raise ValueError(f"{what}: need one value per member ({b}) or a mapping by group, got {arr.size} values")
    return arr


class ForceDensityNode(Node):
    """Equilibrium geometry for given force densities (per member, or per group/class).

    With fixed nodes, a singular or ill-conditioned free part (no unique equilibrium: a part held by
    nothing, or a self-stressed tensegrity held at coplanar nodes) is an error that names the nodes.
    """

    type_name = "formfinding.force_density"
    structure = Input(type=Structure, doc="topology, fixed nodes and the positions of fixed nodes")
    force_densities = Input(doc="N/m: a number, one per member, or {group or class: value}")
    loads = Input(None, doc="N: optional (N x 3) nodal loads (needs fixed nodes)")
    use_fixed = Param(True, type=bool, doc="hold the structure's fixed nodes (false: free-standing null space)")
    result = Output(type=Structure, doc="the structure at equilibrium, with its force densities")
    positions = Output(doc="(N x 3) equilibrium positions, m")
    forces = Output(doc="member forces, N (tension positive)")

    def compute(self, structure: Structure, force_densities: Any, loads: Any) -> dict[str, Any]:
        q = _per_member_values(structure, force_densities, "force_densities")
        fixed = structure.fixed if self.params["use_fixed"] else np.zeros(structure.node_count, bool)
        if loads is not None:
            loads = np.asarray(loads, float)
            if loads.shape not in ((3,), (structure.node_count, 3)):
                raise ValueError(f"loads must be (N x 3) = ({structure.node_count} x 3) or one 3-vector, "
                                 f"got shape {loads.shape}")
        X = solve_force_density(structure, q, fixed=fixed, loads=loads)
        result = structure.replace(positions=X, force_density=q)
        return {"result": result, "positions": X, "forces": q * result.lengths()}


class AdaptiveForceDensityNode(Node):
    """Self-equilibrium with one force density per member class (Zhang-Ohsaki AFDM + Gauss-Newton)."""

    type_name = "formfinding.adaptive_force_density"
    structure = Input(type=Structure, doc="the design (topology, classes, design positions, EA)")
    prestress = Input(1.0, type=float, unit="N", doc="force in the most tensioned cable")
    start = Param("geometry", type=str, choices=("geometry", "force_density"),
                  doc="geometry: Gauss-Newton from the design; force_density: Zhang-Ohsaki iteration first")
    initial = Param({}, type=dict, doc="start force densities per class (start: force_density)")
    tolerance = Param(1e-12, type=float, doc="force imbalance / largest member force to reach")
    result = Output(type=Structure, doc="equilibrium positions, force densities and rest lengths")
    force_densities = Output(type=dict, doc="N/m per member class")
    forces = Output(doc="member forces, N")
    lengths = Output(doc="member lengths, m")
    iterations = Output(type=int)
    residual = Output(type=float, doc="force imbalance / largest member force")

    def compute(self, structure: Structure, prestress: float) -> dict[str, Any]:
        p = self.params
        r = adaptive_force_density(structure, class_force_densities=p["initial"], start=p["start"],
                                   prestress=prestress, tol=p["tolerance"])
        return {"result": r.structure, "force_densities": r.class_force_densities, "forces": r.forces,
                "lengths": r.lengths, "iterations": r.iterations, "residual": r.residual}


class StabilityNode(Node):
    """Super-stability, self-stress states, mechanisms and the force density matrix's spectrum."""

    type_name = "formfinding.stability"
    structure = Input(type=Structure, doc="a structure with force densities")
    free_standing = Param(True, type=bool, doc="ignore fixed nodes (tensegrity self-equilibrium)")
    report = Output(type=StabilityReport, doc="readable report (print it)")
    super_stable = Output(type=bool)
    self_stress_states = Output(type=int)
    mechanisms = Output(type=int)
    spectrum = Output(doc="every eigenvalue of the force density matrix, ascending, N/m")

    def compute(self, structure: Structure) -> dict[str, Any]:
        if self.params["free_standing"] and structure.fixed.any():
            structure = structure.replace(fixed=np.zeros(structure.node_count, bool))
        rep = stability(structure)
        return {"report": rep, "super_stable": rep.super_stable, "self_stress_states": rep.self_stress_states,
                "mechanisms": rep.mechanisms, "spectrum": rep.spectrum}
