"""Fixtures shared by the test modules."""
from __future__ import annotations

import textwrap

import pytest
from hypothesis import HealthCheck, settings

import flowgraph

# Property tests (hypothesis): a small default for every run and CI; a deep run with
#   python -m pytest tests/test_properties.py --hypothesis-profile=long
settings.register_profile("default", max_examples=60, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("long", max_examples=5000, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("default")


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
