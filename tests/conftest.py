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


def pytest_addoption(parser):
    parser.addoption("--all", action="store_true",
                     help="also run the tests marked slow or emulator (CI runs everything: the README's test command)")


def pytest_collection_modifyitems(config, items):
    """The default run leaves out what is marked slow or emulator (under 2 minutes); --all runs everything."""
    if config.getoption("--all") or config.option.markexpr:
        return
    skip = pytest.mark.skip(reason="slow or emulator: run with --all (CI does)")
    for item in items:
        if "slow" in item.keywords or "emulator" in item.keywords:
            item.add_marker(skip)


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
