"""``plot.*``: the paper's figures (strain maps, workspaces) as PNG and SVG, drawn live or once."""
