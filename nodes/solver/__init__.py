"""``goals.*`` and ``solver.relax``: goal families (one per file) and the relaxation solvers."""
