"""solver.relax's view: what the studio's viewport draws of a relaxation (points, members, supports, loads)."""
from __future__ import annotations

import numpy as np
import pytest

import flowgraph


def test_the_view_of_a_loaded_cable_shows_its_supports_and_its_load_along_the_force():
    # a cable of two segments between two supports, its middle pulled down by 10 N
    g = flowgraph.load({"flowgraph": 1, "nodes": {
        "pts": {"type": "core.value", "params": {"value": [[0, 0, 0], [1, 0, 0], [2, 0, 0]]}},
        "cable": {"type": "goals.cable", "params": {"pairs": [[0, 1], [1, 2]], "EA": 1000.0, "prestrain": 0.0},
                  "in": {"points": "pts.value"}},
        "fix": {"type": "goals.anchor", "params": {"indices": [0, 2]}, "in": {"points": "pts.value"}},
        "pull": {"type": "goals.load", "params": {"indices": [1], "force": [0, 0, -10.0]}},
        "all": {"type": "goals.merge", "params": {"count": 3},
                "in": {"goals1": "cable.goal", "goals2": "fix.goal", "goals3": "pull.goal"}},
        "relax": {"type": "solver.relax", "params": {"mode": "static"},
                  "in": {"points": "pts.value", "goals": "all.goals"}},
    }})
    g.solve()
    assert not g.problems, {k: v.message for k, v in g.problems.items()}
    view = g.get("relax.view")
    geo = view.flowgraph_preview()
    x = g.get("relax.points")
    assert np.allclose(geo["points"], x)
    assert geo["fixed"] == [0, 2]
    # no structure given: the cable goal's pairs are the members, with their strain
    assert [(s["a"], s["b"], s["kind"]) for s in geo["segments"]] == [(0, 1, "cable"), (1, 2, "cable")]
    assert all(s["value"] is not None and s["value"] > 0 for s in geo["segments"])    # stretched by the load
    (load,) = geo["loads"]
    start, end = np.array(load["from"]), np.array(load["to"])
    assert np.allclose(start, x[1])
    direction = (end - start) / np.linalg.norm(end - start)
    assert np.allclose(direction, [0, 0, -1])                       # along the force
    assert np.linalg.norm(end - start) == pytest.approx(0.2 * np.ptp(x, axis=0).max())   # scaled to the size
