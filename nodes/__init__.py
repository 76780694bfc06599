"""flowgraph_nodes: the built-in node library of flowgraph (the folder ``nodes/`` of the project).

Each subpackage is a plugin exactly like a user's: the engine finds it through the
``flowgraph.nodes`` entry points in ``pyproject.toml``, never by name.  See ``ARCHITECTURE.md``
for what each subpackage owns and the direction of imports between them.
"""
