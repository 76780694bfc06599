"""Graph specs as Graphviz DOT and Mermaid text (``flowgraph dot``).

Nodes are drawn with their id and type; wires go from ``node.port`` to
``node.port``; delayed wires are dashed and labelled with their delay.
Both functions read only the plain spec, so they work on any valid file.
"""
from __future__ import annotations

from .spec import GraphSpec

__all__ = ["to_dot", "to_mermaid"]


def _q(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def to_dot(spec: GraphSpec) -> str:
    """The graph as a Graphviz ``digraph``; render with ``dot -Tsvg``."""
    lines = [f"digraph {_q(spec.name or 'graph')} {{", "  rankdir=LR;",
             '  node [shape=box, style="rounded", fontname="Helvetica"];',
             '  edge [fontname="Helvetica", fontsize=10];']
    for n in spec.nodes.values():
        lines.append(f"  {_q(n.id)} [label={_q(n.id + chr(10) + n.type)}];")
    for n in spec.nodes.values():
        for port, w in n.inputs.items():
            attrs = [f"label={_q(f'{w.port} → {port}')}"]
            if w.delay:
                attrs = [f"label={_q(f'{w.port} → {port} (delay {w.delay})')}", "style=dashed"]
            lines.append(f"  {_q(w.node)} -> {_q(n.id)} [{', '.join(attrs)}];")
    for name, w in spec.outputs.items():
        out_id = f"output:{name}"
        lines.append(f"  {_q(out_id)} [label={_q(name)}, shape=plaintext];")
        lines.append(f"  {_q(w.node)} -> {_q(out_id)} [label={_q(w.port)}];")
    lines.append("}")
    return "\n".join(lines) + "\n"


def _mid(text: str) -> str:
    return "n_" + "".join(c if c.isalnum() else "_" for c in text)


def to_mermaid(spec: GraphSpec) -> str:
    """The graph as a Mermaid ``flowchart`` (renders in GitHub Markdown)."""
    lines = ["flowchart LR"]
    for n in spec.nodes.values():
        lines.append(f'  {_mid(n.id)}["{n.id}<br/><small>{n.type}</small>"]')
    for n in spec.nodes.values():
        for port, w in n.inputs.items():
            arrow = "-.->" if w.delay else "-->"
            label = f"{w.port} → {port}" + (f" (delay {w.delay})" if w.delay else "")
            lines.append(f'  {_mid(w.node)} {arrow}|"{label}"| {_mid(n.id)}')
    for name, w in spec.outputs.items():
        lines.append(f'  {_mid("out_" + name)}(["{name}"])')
        lines.append(f'  {_mid(w.node)} -->|"{w.port}"| {_mid("out_" + name)}')
    return "\n".join(lines) + "\n"
