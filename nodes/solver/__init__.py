"""``goals.*`` and ``solver.relax``: goal families (one per file) and the relaxation solvers.

The solver's public interface for other subpackages (import these from here, not from modules):
goal classes, :class:`Relaxation` (a warm-startable solve), :class:`RelaxResult`,
:func:`relax` (one-shot), :func:`flatten_goals`, :class:`DivergenceError` and
:func:`single_threaded_blas`.
"""
from .blas import single_threaded_blas
from .relax import (Anchor, Angle, Collide, DivergenceError, Goal, Load, Members, Plane, Relaxation, RelaxResult,
                    Tendon, flatten_goals, relax)

__all__ = ["Anchor", "Angle", "Collide", "DivergenceError", "Goal", "Load", "Members", "Plane", "Relaxation",
           "RelaxResult", "Tendon", "flatten_goals", "relax", "single_threaded_blas"]
