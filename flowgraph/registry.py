"""The registry of node types: one place that maps type names to :class:`NodeType`.

Node types come from modules, and a module is a plugin.  The engine knows no plugin by name:

* installed distributions declare entry points in the group ``flowgraph.nodes`` whose value is
  a module or a package (``mylib.nodes``); a package contributes every public submodule, found
  recursively (names starting with ``_`` are private and skipped).  flowgraph's own library
  is found this way, like any other.  **An entry point's name is the type
  prefix it provides**: the registry imports a plugin only when a type of its prefix is first
  asked for, so ``flowgraph run`` does not pay for libraries a graph never uses.  A plugin that
  provides several prefixes declares one entry point per prefix (with the same value); a type
  found under no entry point of its prefix makes the registry load them all;
* files and folders given with ``--nodes PATH`` (every ``*.py`` in a folder).

A module contributes every :class:`NodeType` bound at its top level (what ``@node`` returns) and
every :class:`Node` subclass defined in it that has a ``type_name``.  Two modules defining the same
type name is an error, not a silent override.  A plugin that fails to import raises
:class:`RegistryError` naming the plugin and the original exception.
"""
from __future__ import annotations

import difflib
import hashlib
import importlib
import importlib.util
import pkgutil
import sys
import traceback
from importlib import metadata
from pathlib import Path
from types import ModuleType
from typing import Iterable

from .errors import RegistryError
from .node import Node, NodeType, node_type_from_class

__all__ = ["Registry", "collect_node_types", "ENTRY_POINT_GROUP"]

ENTRY_POINT_GROUP = "flowgraph.nodes"


def collect_node_types(module: ModuleType, origin: str | None = None) -> list[NodeType]:
    """Every node type a module defines at its top level (``origin`` names it in errors)."""
    found: list[NodeType] = []
    for value in list(vars(module).values()):
        if isinstance(value, NodeType):
            found.append(value)
        elif (isinstance(value, type) and issubclass(value, Node) and value is not Node
              and value.__module__ == module.__name__ and value.__dict__.get("type_name")):
            try:
                found.append(node_type_from_class(value))
            except TypeError as exc:
                raise RegistryError(f"{origin or module.__name__}: {exc}") from None
    return found


def _where(path: Path, exc: BaseException) -> str:
    """``path:line``: the plugin file and the line of it where ``exc`` was raised (a SyntaxError's own)."""
    if isinstance(exc, SyntaxError) and exc.lineno:
        return f"{path}:{exc.lineno}"
    full = str(path.resolve())
    lines = [fr.lineno for fr in traceback.extract_tb(exc.__traceback__) if fr.filename in (full, str(path))]
    return f"{path}:{lines[-1]}" if lines else str(path)


class Registry:
    """Node types by name, loaded lazily from the built-in package and plugins.

    Examples
    --------
    >>> reg = Registry.default()
    >>> reg.get("core.value").name
    'core.value'
    """

    def __init__(self) -> None:
        self._types: dict[str, NodeType] = {}
        self._origin: dict[str, str] = {}
        # entry points not yet imported, by name (the type prefix they provide)
        self._pending: dict[str, list[metadata.EntryPoint]] = {}
        self._loaded_modules: set[str] = set()

    # -- construction -----------------------------------------------------------------------------
    @classmethod
    def default(cls, paths: Iterable[str | Path] = (), *, entry_points: bool = True) -> "Registry":
        """Installed plugins (flowgraph's own library among them) and the given plugin paths."""
        reg = cls()
        if entry_points:
            reg.add_entry_points(metadata.entry_points(group=ENTRY_POINT_GROUP))
        for path in paths:
            reg.load_path(path)
        return reg

    def add_entry_points(self, entry_points: Iterable[metadata.EntryPoint]) -> None:
        """Plugins to import when a type of their prefix (the entry point's name) is asked for."""
        for ep in entry_points:
            self._pending.setdefault(ep.name, []).append(ep)

    def add(self, node_type: NodeType, origin: str = "") -> None:
        """Register one node type (origin names where it came from, for messages)."""
        name = node_type.name
        # A plugin of this prefix must be in first, or another one redefining one of its
        # types would silently shadow it until something loads everything.
        self._load_prefix(name.split(".", 1)[0])
        if name in self._types and self._types[name] is not node_type:
            raise RegistryError(f"node type {name!r} is defined twice: in {self._origin[name]} and in {origin}")
        self._types[name] = node_type
        self._origin[name] = origin or node_type.module

    def add_module(self, module: ModuleType, origin: str | None = None) -> list[NodeType]:
        types = collect_node_types(module, origin)
        for nt in types:
            self.add(nt, origin or module.__name__)
        self._loaded_modules.add(module.__name__)
        return types

    def load_module(self, name: str, origin: str | None = None) -> list[NodeType]:
        """Import a plugin module, or a package and all its public submodules, and add their types."""
        if name in self._loaded_modules:
            return []
        module = self._import(name, origin)
        loaded = self.add_module(module, origin or name)
        if hasattr(module, "__path__"):             # a package: every public submodule, recursively
            for info in pkgutil.walk_packages(module.__path__, prefix=name + "."):
                if any(part.startswith("_") for part in info.name.split(".")):
                    continue
                if info.name not in self._loaded_modules:
                    loaded += self.add_module(self._import(info.name, origin), origin or info.name)
        return loaded

    @staticmethod
    def _import(name: str, origin: str | None) -> ModuleType:
        try:
            return importlib.import_module(name)
        except Exception as exc:  # a plugin's own failure: name it, keep the cause
            raise RegistryError(f"could not load node plugin {origin or name}: {type(exc).__name__}: {exc}") from exc

    def load_path(self, path: str | Path) -> list[NodeType]:
        """Load node types from a ``.py`` file or from every ``.py`` file in a folder."""
        p = Path(path)
        if p.is_dir():
            files = sorted(f for f in p.glob("*.py") if not f.name.startswith("_"))
            if not files:
                raise RegistryError(f"--nodes {path}: the folder has no .py files")
        elif p.is_file() and p.suffix == ".py":
            files = [p]
        else:
            raise RegistryError(f"--nodes {path}: not a .py file or a folder")
        loaded: list[NodeType] = []
        for f in files:
            # a stable module name per file: its stem plus a digest of its full path (no collisions)
            full = str(f.resolve())
            stem = "".join(c if c.isalnum() else "_" for c in f.stem)
            modname = f"flowgraph_user_nodes.{stem}_{hashlib.sha1(full.encode()).hexdigest()[:10]}"
            if modname in sys.modules and modname in self._loaded_modules:
                continue
            spec = importlib.util.spec_from_file_location(modname, f)
            if spec is None or spec.loader is None:
                raise RegistryError(f"cannot import node plugin {f}")
            module = importlib.util.module_from_spec(spec)
            sys.modules[modname] = module
            try:
                spec.loader.exec_module(module)
            except Exception as exc:
                del sys.modules[modname]
                raise RegistryError(f"could not load node plugin {_where(f, exc)}: {type(exc).__name__}: {exc}") from exc
            loaded += self.add_module(module, str(f))
        return loaded

    # -- lookup -----------------------------------------------------------------------------------
    def _load_prefix(self, prefix: str) -> None:
        for ep in self._pending.pop(prefix, ()):
            self.load_module(ep.value, origin=f"entry point {ep.name} ({ep.value})")

    def load_all(self) -> None:
        """Import every installed plugin (for listings and suggestions)."""
        while self._pending:
            self._load_prefix(next(iter(self._pending)))

    def find(self, name: str) -> NodeType | None:
        """The node type called ``name``, or None."""
        nt = self._types.get(name)
        if nt is None:
            self._load_prefix(name.split(".", 1)[0])
            nt = self._types.get(name)
        if nt is None and self._pending:
            # not where its prefix says: a module may hold types of other prefixes too
            self.load_all()
            nt = self._types.get(name)
        return nt

    def get(self, name: str) -> NodeType:
        """The node type called ``name``.

        Raises
        ------
        RegistryError
            If there is none; the message suggests the closest names.
        """
        nt = self.find(name)
        if nt is None:
            raise RegistryError(f"unknown node type {name!r}{self.suggest(name)}")
        return nt

    def suggest(self, name: str) -> str:
        """A ``" (did you mean ...?)"`` hint for a misspelt type name, or ``""``."""
        self.load_all()
        close = difflib.get_close_matches(name, list(self._types), n=3, cutoff=0.8)
        if not close:
            short = name.rsplit(".", 1)[-1]
            close = [t for t in self._types if t.rsplit(".", 1)[-1] == short][:3]
        return f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""

    def names(self) -> list[str]:
        self.load_all()
        return sorted(self._types)

    def __iter__(self):
        return iter(self.names())

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and self.find(name) is not None

    def origin(self, name: str) -> str:
        return self._origin.get(name, "")
