"""The solvers' one error: a relaxation that diverged."""
from __future__ import annotations

__all__ = ["DivergenceError"]


class DivergenceError(RuntimeError):
    """The solver produced non-finite values or particles ran away (the message names which and when)."""
