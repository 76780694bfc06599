"""Tests of the node type registry (flowgraph.registry): lazy built-ins, plugins, entry points."""
from __future__ import annotations

import sys
import textwrap

import pytest

import flowgraph
from flowgraph import NodeType, Registry, RegistryError
from flowgraph.registry import ENTRY_POINT_GROUP, collect_node_types

FAKE_PREFIX = "fgtest_"      # every module this file creates is named fgtest_*


@pytest.fixture(autouse=True)
def forget_fake_modules():
    """Remove modules this file imports (fake packages, plugins, entry points) afterwards."""
    yield
    for name in list(sys.modules):
        if name.startswith(FAKE_PREFIX) or name.startswith("flowgraph_user_nodes."):
            del sys.modules[name]


def write(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text))
    return path


PLUGIN = """
    from flowgraph import Input, Node, Output, Param, node

    @node("my.scale")
    def scale(x: float = Input(0.0, unit="m", doc="a length"), factor: float = 2.0) -> float:
        '''Multiply a length by a factor.'''
        return x * factor

    class Smooth(Node):
        '''Exponential moving average of its input.'''
        type_name = "my.smooth"
        x = Input(0.0, type=float)
        alpha = Input(0.5, type=float)
        y = Output(float)

        def setup(self):
            self.state = None

        def compute(self, x, alpha):
            self.state = x if self.state is None else alpha * x + (1 - alpha) * self.state
            return self.state

    class Base(Node):
        '''No type_name: an abstract helper, not a node type.'''

    def helper(x):
        return x
"""


# --------------------------------------------------------------------------
# Plugins load lazily, by prefix (the entry point's name); flowgraph's own library is one
# --------------------------------------------------------------------------

def test_builtins_are_not_imported_until_asked_for(monkeypatch):
    """The built-in library comes through its entry points; only the asked prefix's plugin is imported."""
    # forgotten for this test only: the modules are put back after it, so that later tests (pickling a
    # worker function by reference, say) see the same module objects as before
    for name in [m for m in sys.modules if m.startswith("flowgraph_nodes.robot")]:
        monkeypatch.delitem(sys.modules, name)
    reg = Registry.default()
    assert reg._loaded_modules == set()
    assert [ep.value for ep in reg._pending["core"]] == ["flowgraph_nodes.core"]
    assert [ep.value for ep in reg._pending["kinematics"]] == ["flowgraph_nodes.robot"]
    assert reg._types == {}
    nt = reg.get("core.value")
    assert isinstance(nt, NodeType) and nt.name == "core.value"
    # only flowgraph_nodes.core (a package: it and its public modules) was imported
    assert reg._loaded_modules == {"flowgraph_nodes.core", "flowgraph_nodes.core.csvlog", "flowgraph_nodes.core.nodes"}
    assert "core" not in reg._pending and "kinematics" in reg._pending
    assert "flowgraph_nodes.robot.kinematics" not in sys.modules
    assert {nt.module for nt in reg._types.values()} == {"flowgraph_nodes.core.nodes", "flowgraph_nodes.core.csvlog"}
    assert reg.origin("core.value") == "entry point core (flowgraph_nodes.core)"


def test_the_engine_names_no_plugin():
    """flowgraph/ holds no hard-coded library name: the built-ins are found as entry points."""
    from pathlib import Path

    engine = Path(flowgraph.__file__).parent
    for f in engine.glob("*.py"):
        assert "flowgraph_nodes" not in f.read_text(), f.name


@pytest.fixture
def fake_builtins(tmp_path, monkeypatch):
    """A plugin package with modules alpha, beta and _private, declared under the prefixes alpha and beta."""
    pkg = tmp_path / "fgtest_builtins"
    write(pkg / "__init__.py", "")
    write(pkg / "alpha.py", """
        from flowgraph import node

        @node("alpha.one")
        def one(x: float = 1.0) -> float:
            return x
        """)
    write(pkg / "beta" / "__init__.py", "")
    write(pkg / "beta" / "nodes.py", """
        from flowgraph import node

        @node("beta.two")
        def two(x: float = 2.0) -> float:
            return x

        @node("delta.four")
        def four(x: float = 4.0) -> float:
            return x
        """)
    write(pkg / "_private.py", """
        from flowgraph import node

        @node("private.hidden")
        def hidden() -> float:
            return 0.0
        """)
    monkeypatch.syspath_prepend(str(tmp_path))
    from importlib.metadata import EntryPoint

    return [EntryPoint("alpha", "fgtest_builtins.alpha", ENTRY_POINT_GROUP),
            EntryPoint("beta", "fgtest_builtins.beta", ENTRY_POINT_GROUP)]


def test_only_the_plugin_of_the_asked_prefix_is_imported(fake_builtins):
    reg = Registry()
    reg.add_entry_points(fake_builtins)
    assert sorted(reg._pending) == ["alpha", "beta"]
    assert reg.get("alpha.one").name == "alpha.one"
    assert "fgtest_builtins.alpha" in sys.modules
    assert "fgtest_builtins.beta" not in sys.modules
    assert reg._loaded_modules == {"fgtest_builtins.alpha"}
    # a name found under no plugin of its prefix makes the registry look in all of them
    # (a plugin may define types of other prefixes too); nothing matches here
    assert reg.find("gamma.three") is None
    assert "fgtest_builtins.beta.nodes" in sys.modules


def test_a_type_outside_its_prefix_plugin_is_found(fake_builtins):
    reg = Registry()
    reg.add_entry_points(fake_builtins)
    assert reg.get("delta.four").name == "delta.four"      # defined in beta/nodes.py


def test_listing_loads_every_plugin_but_not_private_modules(fake_builtins):
    reg = Registry()
    reg.add_entry_points(fake_builtins)
    assert reg.names() == ["alpha.one", "beta.two", "delta.four"]
    assert "fgtest_builtins.beta.nodes" in sys.modules
    assert "fgtest_builtins._private" not in sys.modules
    assert list(reg) == ["alpha.one", "beta.two", "delta.four"]
    assert "beta.two" in reg and "private.hidden" not in reg and 3 not in reg


def test_default_registry_knows_the_core_nodes():
    reg = Registry.default()
    assert [n for n in reg.names() if n.startswith("core.")] == [
        "core.csv_write", "core.expression", "core.format", "core.list_item", "core.print", "core.range",
        "core.series", "core.throttle", "core.timer", "core.value"]


# --------------------------------------------------------------------------
# Unknown types
# --------------------------------------------------------------------------

def test_unknown_type_suggests_close_names():
    reg = Registry.default()
    with pytest.raises(RegistryError) as info:
        reg.get("core.valeu")
    assert str(info.value).startswith("unknown node type 'core.valeu' (did you mean 'core.value'")
    assert str(info.value).endswith("?)")


def test_unknown_type_suggests_by_short_name():
    reg = Registry.default()
    with pytest.raises(RegistryError, match=r"^unknown node type 'zzzzzzzzzz\.print' \(did you mean 'core\.print'\?\)$"):
        reg.get("zzzzzzzzzz.print")


def test_unknown_type_without_any_close_name():
    reg = Registry.default()
    with pytest.raises(RegistryError) as info:
        reg.get("qqq")
    assert str(info.value) == "unknown node type 'qqq'"
    assert reg.find("qqq") is None
    assert reg.suggest("qqq") == ""


# --------------------------------------------------------------------------
# Plugins from files and folders
# --------------------------------------------------------------------------

def test_load_path_file_with_functions_and_classes(tmp_path):
    f = write(tmp_path / "my_nodes.py", PLUGIN)
    reg = Registry.default()
    loaded = reg.load_path(f)
    assert sorted(nt.name for nt in loaded) == ["my.scale", "my.smooth"]
    scale, smooth = reg.get("my.scale"), reg.get("my.smooth")
    assert list(scale.inputs) == ["x", "factor"]
    assert scale.inputs["x"].unit == "m" and scale.inputs["x"].doc == "a length"
    assert scale.summary == "Multiply a length by a factor."
    assert not scale.stateful
    assert smooth.stateful and list(smooth.inputs) == ["x", "alpha"] and list(smooth.outputs) == ["y"]
    assert reg.origin("my.scale") == str(f)
    assert scale(3.0, 2.0) == 6.0                     # a decorated function stays callable
    # the helper class without type_name and the plain function are not node types
    assert [n for n in reg.names() if n.startswith("my.")] == ["my.scale", "my.smooth"]


def test_plugin_nodes_run_in_a_graph(tmp_path):
    f = write(tmp_path / "my_nodes.py", PLUGIN)
    g = flowgraph.load("""
flowgraph: 1
nodes:
  a: {type: core.value, params: {value: 4.0}}
  s: {type: my.scale, params: {factor: 3}, in: {x: a.value}}
  m: {type: my.smooth, in: {x: s.result}}
""", nodes=[f])
    g.solve()
    assert g.get("s.result") == 12.0
    assert g.get("m.y") == 12.0
    g.set("a.value", 0.0)
    g.solve()
    assert g.get("m.y") == 6.0                        # state kept between solves
    g.close()


def test_load_path_folder(tmp_path):
    folder = tmp_path / "plugins"
    write(folder / "one.py", PLUGIN)
    write(folder / "two.py", """
        from flowgraph import node

        @node("other.neg")
        def neg(x: float = 0.0) -> float:
            return -x
        """)
    write(folder / "_skip.py", "raise RuntimeError('never imported')\n")
    write(folder / "notes.txt", "not python")
    reg = Registry.default([folder])
    assert reg.get("other.neg").name == "other.neg"
    assert reg.origin("other.neg") == str(folder / "two.py")
    assert reg.origin("my.smooth") == str(folder / "one.py")


def test_loading_the_same_file_twice_is_harmless(tmp_path):
    f = write(tmp_path / "my_nodes.py", PLUGIN)
    reg = Registry.default()
    assert len(reg.load_path(f)) == 2
    assert reg.load_path(f) == []
    # a new registry loads it afresh
    reg2 = Registry.default([f])
    assert reg2.get("my.scale") is not reg.get("my.scale")


def test_load_path_empty_folder(tmp_path):
    folder = tmp_path / "empty"
    folder.mkdir()
    write(folder / "_only_private.py", "")
    with pytest.raises(RegistryError) as info:
        Registry.default([folder])
    assert str(info.value) == f"--nodes {folder}: the folder has no .py files"


@pytest.mark.parametrize("name", ["missing.py", "nodes.txt"])
def test_load_path_not_a_python_file(tmp_path, name):
    path = tmp_path / name
    if name.endswith(".txt"):
        path.write_text("x")
    with pytest.raises(RegistryError) as info:
        Registry().load_path(path)
    assert str(info.value) == f"--nodes {path}: not a .py file or a folder"


def test_duplicate_type_across_two_plugin_files_names_both(tmp_path):
    a = write(tmp_path / "a" / "plug.py", """
        from flowgraph import node

        @node("dup.thing")
        def thing(x: float = 0.0) -> float:
            return x
        """)
    b = write(tmp_path / "b" / "plug.py", """
        from flowgraph import Node, Output

        class Thing(Node):
            type_name = "dup.thing"
            out = Output(float)

            def compute(self):
                return 1.0
        """)
    with pytest.raises(RegistryError) as info:
        Registry.default([a, b])
    assert str(info.value) == f"node type 'dup.thing' is defined twice: in {a} and in {b}"


def test_plugin_redefining_a_builtin_type_is_an_error_at_once(tmp_path):
    f = write(tmp_path / "shadow.py", """
        from flowgraph import node

        @node("core.value")
        def value(value: float = 0.0) -> float:
            return value
        """)
    # not a silent override that only fails later, when something lists all types
    with pytest.raises(RegistryError) as info:
        Registry.default([f])
    assert str(info.value) == f"node type 'core.value' is defined twice: in entry point core (flowgraph_nodes.core) and in {f}"


def test_plugin_reexporting_a_builtin_class_does_not_redefine_it(tmp_path):
    f = write(tmp_path / "reexport.py", """
        from flowgraph_nodes.core.nodes import Timer
        from flowgraph import node

        @node("re.one")
        def one() -> float:
            return 1.0
        """)
    reg = Registry.default([f])
    assert reg.get("core.timer").module == "flowgraph_nodes.core.nodes"
    assert reg.origin("core.timer") == "entry point core (flowgraph_nodes.core)"
    assert reg.get("re.one").name == "re.one"


def test_plugin_that_raises_on_import(tmp_path):
    f = write(tmp_path / "broken.py", """
        from flowgraph import node
        x = 1 / 0
        """)
    with pytest.raises(RegistryError) as info:
        Registry.default([f])
    assert str(info.value) == f"could not load node plugin {f}:3: ZeroDivisionError: division by zero"
    assert isinstance(info.value.__cause__, ZeroDivisionError)
    assert not any(m.startswith("flowgraph_user_nodes.") and "broken" in m for m in sys.modules)


def test_plugin_with_a_syntax_error(tmp_path):
    f = write(tmp_path / "syntax.py", "def oops(:\n")
    with pytest.raises(RegistryError) as info:
        Registry().load_path(f)
    assert str(info.value).startswith(f"could not load node plugin {f}:1: SyntaxError: ")
    assert isinstance(info.value.__cause__, SyntaxError)


def test_plugin_that_imports_a_missing_module(tmp_path):
    f = write(tmp_path / "needs.py", "import fgtest_no_such_module\n")
    with pytest.raises(RegistryError) as info:
        Registry().load_path(f)
    assert str(info.value) == (f"could not load node plugin {f}:1: ModuleNotFoundError: "
                               "No module named 'fgtest_no_such_module'")


@pytest.mark.parametrize("name, signature, expected", [
    ("Bad", "b, a", "compute(self, a, b), not compute(self, b, a)"),     # wrong order
    ("Short", "a", "compute(self, a, b), not compute(self, a)"),         # an input missing
])
def test_node_class_whose_compute_does_not_match_its_ports(tmp_path, name, signature, expected):
    f = write(tmp_path / f"{name.lower()}.py", f"""
        from flowgraph import Input, Node, Output

        class {name}(Node):
            type_name = "bad.{name.lower()}"
            a = Input(0.0)
            b = Input(0.0)
            out = Output(float)

            def compute(self, {signature}):
                return a
        """)
    with pytest.raises(RegistryError) as info:
        Registry.default([f])
    assert str(info.value) == f"{f}: {name}.compute must take the inputs in port order: {expected}"


def test_node_class_with_star_args_compute_is_accepted(tmp_path):
    f = write(tmp_path / "star.py", """
        from flowgraph import Input, Node, Output

        class Sum(Node):
            type_name = "ok.sum"
            a = Input(1.0)
            b = Input(2.0)
            out = Output(float)

            def compute(self, *xs):
                return sum(xs)
        """)
    reg = Registry.default([f])
    assert list(reg.get("ok.sum").inputs) == ["a", "b"]


def test_function_node_with_star_args_is_a_load_error(tmp_path):
    f = write(tmp_path / "starfn.py", """
        from flowgraph import node

        @node("bad.star")
        def star(*args):
            return 0
        """)
    with pytest.raises(RegistryError) as info:
        Registry().load_path(f)
    assert str(info.value) == (f"could not load node plugin {f}:4: TypeError: node 'bad.star': "
                               "argument 'args' must be positional-or-keyword")


def test_collect_node_types_of_a_module():
    import flowgraph_nodes.core.csvlog
    import flowgraph_nodes.core.nodes
    names = sorted(nt.name for nt in collect_node_types(flowgraph_nodes.core.nodes))
    assert names == ["core.expression", "core.format", "core.list_item", "core.print",
                     "core.range", "core.series", "core.throttle", "core.timer", "core.value"]
    assert [nt.name for nt in collect_node_types(flowgraph_nodes.core.csvlog)] == ["core.csv_write"]


def test_add_the_same_type_twice_is_fine_but_another_with_its_name_is_not():
    reg = Registry()
    nt = flowgraph.node("t.f")(lambda x=0.0: x)
    reg.add(nt, "here")
    reg.add(nt, "here again")
    other = flowgraph.node("t.f")(lambda x=1.0: x)
    with pytest.raises(RegistryError, match=r"^node type 't\.f' is defined twice: in here again and in there$"):
        reg.add(other, "there")


# --------------------------------------------------------------------------
# Entry points of installed distributions
# --------------------------------------------------------------------------

def make_distribution(site, dist: str, entry_points: dict[str, str], modules: dict[str, str]):
    """A fake installed distribution: ``<dist>-1.0.dist-info`` and its modules, in ``site``."""
    info = site / f"{dist}-1.0.dist-info"
    write(info / "METADATA", f"""\
        Metadata-Version: 2.1
        Name: {dist}
        Version: 1.0
        """)
    lines = [f"[{ENTRY_POINT_GROUP}]"] + [f"{k} = {v}" for k, v in entry_points.items()]
    (info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    for name, text in modules.items():
        write(site / f"{name}.py", text)


EP_MODULE = """
    from flowgraph import node

    @node("fakeep.double")
    def double(x: float = 1.0) -> float:
        '''Twice x.'''
        return 2 * x
"""


def test_entry_point_plugin_is_found(tmp_path, monkeypatch):
    site = tmp_path / "site"
    make_distribution(site, "fgtest_fake_plugin", {"fake": "fgtest_ep_nodes"}, {"fgtest_ep_nodes": EP_MODULE})
    monkeypatch.syspath_prepend(str(site))
    reg = Registry.default()
    assert reg.get("fakeep.double").summary == "Twice x."
    assert reg.origin("fakeep.double") == "entry point fake (fgtest_ep_nodes)"
    assert "fakeep.double" in reg.names()
    g = flowgraph.load("flowgraph: 1\nnodes:\n  d: {type: fakeep.double, params: {x: 4}}\n", registry=reg)
    g.solve()
    assert g.get("d.result") == 8.0
    g.close()


def test_entry_points_can_be_turned_off(tmp_path, monkeypatch):
    site = tmp_path / "site"
    make_distribution(site, "fgtest_fake_plugin2", {"fake": "fgtest_ep_nodes2"},
                      {"fgtest_ep_nodes2": EP_MODULE})
    monkeypatch.syspath_prepend(str(site))
    reg = Registry.default(entry_points=False)
    assert reg.find("fakeep.double") is None
    with pytest.raises(RegistryError, match=r"^unknown node type 'fakeep\.double'"):
        reg.get("fakeep.double")
    assert "fakeep.double" not in reg.names()
    assert "fgtest_ep_nodes2" not in sys.modules


def test_entry_points_are_imported_only_when_needed(tmp_path, monkeypatch):
    site = tmp_path / "site"
    make_distribution(site, "fgtest_fake_plugin3", {"fake": "fgtest_ep_nodes3"},
                      {"fgtest_ep_nodes3": EP_MODULE})
    monkeypatch.syspath_prepend(str(site))
    reg = Registry.default()
    reg.get("core.value")
    assert "fgtest_ep_nodes3" not in sys.modules       # a built-in name needs no plugin
    reg.get("fakeep.double")
    assert "fgtest_ep_nodes3" in sys.modules


def test_broken_entry_point_names_the_plugin_but_spares_builtins(tmp_path, monkeypatch):
    site = tmp_path / "site"
    make_distribution(site, "fgtest_broken_plugin", {"broken": "fgtest_no_such_ep_module"}, {})
    monkeypatch.syspath_prepend(str(site))
    reg = Registry.default()
    assert reg.get("core.timer").name == "core.timer"
    with pytest.raises(RegistryError) as info:
        reg.get("somewhere.else")
    assert str(info.value) == ("could not load node plugin entry point broken (fgtest_no_such_ep_module): "
                               "ModuleNotFoundError: No module named 'fgtest_no_such_ep_module'")
