"""The library's docstring examples run (the engine's run through pytest's --doctest-modules).

The folder ``nodes/`` installs as ``flowgraph_nodes``; collecting it by path would import every
module a second time under another name, so its doctests are run here by module name.
"""
from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import flowgraph_nodes

MODULES = sorted(info.name for info in pkgutil.walk_packages(flowgraph_nodes.__path__, prefix="flowgraph_nodes."))


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for test in finder.find(module, name):
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"
