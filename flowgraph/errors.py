"""The one exception hierarchy of flowgraph.

Every error a user can cause carries where it happened: a file, line and column
for graph files (:class:`GraphError`), or a node and port for run-time problems
(:class:`NodeError`).  Loading collects *all* problems of a file and raises them
together as one :class:`GraphValidationError`.
"""
from __future__ import annotations

from dataclasses import dataclass, field


class FlowgraphError(Exception):
    """Base class of every error raised on purpose by flowgraph."""


@dataclass(frozen=True)
class Location:
    """A place in a source file; ``line`` and ``col`` are 1-based (0 = unknown)."""

    file: str = "<graph>"
    line: int = 0
    col: int = 0

    def __str__(self) -> str:
        if self.line:
            return f"{self.file}:{self.line}:{self.col}"
        return self.file


@dataclass
class GraphError(FlowgraphError):
    """One problem in a graph file.

    ``field`` is the dotted path of the offending entry, e.g. ``nodes.b.in.x``.
    ``str(error)`` gives the conventional ``file:line:col: message`` form.
    """

    message: str
    location: Location = field(default_factory=Location)
    field: str = ""

    def __post_init__(self) -> None:
        super().__init__(str(self))

    def __str__(self) -> str:
        where = f" [{self.field}]" if self.field else ""
        return f"{self.location}: {self.message}{where}"


class GraphValidationError(FlowgraphError):
    """All the problems found in one graph file, raised together."""

    def __init__(self, errors: list[GraphError]):
        self.errors = list(errors)
        super().__init__("\n".join(str(e) for e in self.errors))


@dataclass
class ExpressionError(FlowgraphError):
    """A syntax or name error in a ``core.expression`` formula.

    ``offset`` is the 0-based character offset into the expression text.
    """

    message: str
    source: str = ""
    offset: int = 0

    def __post_init__(self) -> None:
        super().__init__(str(self))

    def __str__(self) -> str:
        return f"{self.message} (at column {self.offset + 1} of {self.source!r})"


class NodeError(FlowgraphError):
    """A problem with a node or one of its ports at run time, e.g. a bad ``set``."""

    def __init__(self, node: str, message: str, port: str | None = None):
        self.node = node
        self.port = port
        self.message = message
        where = f"{node}.{port}" if port else node
        super().__init__(f"{where}: {message}")


class RegistryError(FlowgraphError):
    """A node type could not be found or a plugin could not be loaded."""
