"""``goals.*`` and ``solver.relax``: goal families (one per file in ``goals/``) and the relaxation solvers.

The solver's public interface for other subpackages (import these from here, not from modules):
goal classes, :class:`Relaxation` (a warm-startable solve), :class:`RelaxResult`,
:func:`relax` (one-shot), :func:`flatten_goals`, :class:`DivergenceError`,
:func:`single_threaded_blas` and :func:`from_structure` (the goals of a Structure).
"""
from .blas import single_threaded_blas
from .errors import DivergenceError
from .goal import Goal, GoalMoves, flatten_goals
from .goal_nodes import from_structure
from .goals.anchor import Anchor
from .goals.angle import Angle
from .goals.collide import Collide
from .goals.load import Load
from .goals.members import Members
from .goals.plane import Plane
from .goals.tendon import Tendon
from .relax import Relaxation, RelaxResult, pack, relax

__all__ = ["Anchor", "Angle", "Collide", "DivergenceError", "Goal", "GoalMoves", "Load", "Members", "Plane",
           "Relaxation", "RelaxResult", "Tendon", "flatten_goals", "from_structure", "pack", "relax",
           "single_threaded_blas"]
