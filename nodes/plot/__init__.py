"""``plot.*``: the paper's figures (strain maps, workspaces) as PNG and SVG, drawn live or once.

One module per idea:

* :mod:`.strain`: the strain figure, eps = dL / L against configuration (alpha, beta), and how
  samples are laid out (a grid in any order, one varying angle, or scattered);
* :mod:`.workspace`: the range-of-motion figure, stiffness states side by side on shared limits;
* :mod:`.output`: a figure on its own Agg canvas (no pyplot, any thread), image formats, atomic
  writes, paths relative to the graph file;
* :mod:`.nodes`: the ``plot.strain`` and ``plot.workspace`` nodes, with ``plot.strain``'s live mode;
* :mod:`.background`: the worker thread of the live mode's ``background: true``.

matplotlib is imported only when a figure is made.  The plain functions work without a graph::

    from flowgraph_nodes.plot import save_figure, strain_figure
    save_figure(strain_figure(alpha, beta, strains, ["L1", "L2", "L3"]), "out/strain", ["png", "svg"])
"""
from .output import save_figure
from .strain import ALPHA_LABEL, BETA_LABEL, regular_grid, sample_layout, strain_figure
from .workspace import workspace_figure

__all__ = ["ALPHA_LABEL", "BETA_LABEL", "regular_grid", "sample_layout", "strain_figure", "workspace_figure",
           "save_figure"]
