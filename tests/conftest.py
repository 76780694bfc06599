"""Fixtures shared by the test modules."""
from __future__ import annotations

import textwrap

import pytest

import flowgraph


@pytest.fixture
def load():
    """flowgraph.load of dedented YAML text (``flowgraph: 1`` prepended) or a path; every graph is closed afterwards."""
    made = []

    def _load(source, **kw):
        if isinstance(source, str) and "\n" in source:
            source = "flowgraph: 1\n" + textwrap.dedent(source).strip("\n") + "\n"
        g = flowgraph.load(source, **kw)
        made.append(g)
        return g

    yield _load
    for g in made:
        g.close()
