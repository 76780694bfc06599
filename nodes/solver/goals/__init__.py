"""Goal families, one per file (Kangaroo 2's K2Goals: one goal class per file, positions in, moves
and weights out).  Each file holds a family's parameters, energy, kernel, Hessian, result rows
and its ``goals.*`` nodes; the solver finds a family through the goal objects it is given and
the registry finds the nodes by walking this package, so a new family is one new file here (and
its test) with no edit elsewhere.  See :mod:`flowgraph_nodes.solver.goal` for the interface.
"""
