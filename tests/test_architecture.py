"""The house's floors (ARCHITECTURE.md): imports run one way only.

The engine (``flowgraph/``) imports nothing of the node library; inside the library
(``nodes/``, installed as ``flowgraph_nodes``) each subpackage imports only the ones below it.
Checked on the source (every import statement, at module level or inside a function), so a
lazy import against the direction fails as surely as a top-level one.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LIBRARY = ROOT / "nodes"
PACKAGE = "flowgraph_nodes"

#: what each subpackage may import from the library (besides itself); ARCHITECTURE.md draws it
ALLOWED = {
    "core": set(),
    "plot": set(),
    "structure": set(),
    "solver": {"structure"},
    "robot": {"core", "structure", "solver"},
    "live": {"core", "robot"},
    "explore": {"core", "robot", "live", "plot"},
    "control": {"core", "robot", "live", "plot"},
    "calibrate": {"core", "structure", "solver", "robot", "plot"},
}


def imported_modules(path: Path, package: str) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in a file of ``package`` (dotted)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
                names = [mod] if node.module else [f"{mod}.{a.name}" for a in node.names]
            else:
                names = [node.module or ""]
            out += [(node.lineno, n) for n in names]
    return out


def library_files():
    for f in sorted(LIBRARY.rglob("*.py")):
        rel = f.relative_to(LIBRARY).with_suffix("")
        parts = [PACKAGE] + list(rel.parts)
        yield f, ".".join(parts[:-1])        # a package's __init__ is in the package itself


def test_the_subpackages_are_the_documented_ones():
    subs = {p.name for p in LIBRARY.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert subs == set(ALLOWED)
    text = (ROOT / "ARCHITECTURE.md").read_text()
    for sub in ALLOWED:
        assert f"`{sub}`" in text, f"ARCHITECTURE.md does not name the subpackage {sub}"


@pytest.mark.parametrize("path", sorted((ROOT / "flowgraph").rglob("*.py")), ids=lambda p: p.name)
def test_the_engine_imports_no_library(path):
    for line, mod in imported_modules(path, "flowgraph"):
        assert not (mod == PACKAGE or mod.startswith(PACKAGE + ".")), f"{path.name}:{line} imports {mod}"


@pytest.mark.parametrize("path,package", list(library_files()), ids=lambda v: str(v).rsplit("/", 2)[-1])
def test_library_imports_run_downward(path, package):
    parts = package.split(".")
    sub = parts[1] if len(parts) > 1 else None
    for line, mod in imported_modules(path, package):
        if mod == "nodes" or mod.startswith("nodes."):
            pytest.fail(f"{path}:{line} imports {mod}: the library's import name is {PACKAGE}")
        if not mod.startswith(PACKAGE + "."):
            continue
        target = mod.split(".")[1]
        if sub is None or target == sub:
            continue
        assert target in ALLOWED[sub], (f"{path.relative_to(ROOT)}:{line} imports {mod}: {sub} may import only "
                                        f"{sorted(ALLOWED[sub]) or 'nothing'} of the library")


def test_the_checker_sees_a_violation(tmp_path):
    """The check itself can fail: a relative import upward is resolved and caught."""
    f = tmp_path / "x.py"
    f.write_text("def f():\n    from ..robot.model import TendonRobot\n")
    mods = [m for _, m in imported_modules(f, "flowgraph_nodes.solver")]
    assert mods == ["flowgraph_nodes.robot.model"]
    assert "robot" not in ALLOWED["solver"]
