"""One BLAS thread for the small dense and banded solves of the solvers, scoped to each solve.

OpenBLAS starts a thread per core for every call, which on matrices of a few hundred rows
costs more than the arithmetic: a profile of ``graphs/live_strain.yaml`` spent 9.2 of 12.5 s in
the Newton solver's banded solves with two threads, and 1.8 s with one.  Setting the thread
count process-wide would slow a user's own large products, so :func:`single_threaded_blas`
limits it only while a solve runs (threadpoolctl), re-entrantly: nested scopes, as a robot
solve inside an IK step inside a sweep, pay for the switch once.

>>> with single_threaded_blas():
...     with single_threaded_blas():
...         pass
"""
from __future__ import annotations

import contextlib
import threading
from typing import Any, Iterator

__all__ = ["single_threaded_blas"]

_lock = threading.Lock()
_depth = 0
_limiter: Any = None
_controller: Any = None


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Run the block with one BLAS thread (restored when the outermost scope ends)."""
    global _depth, _limiter, _controller
    with _lock:
        if _depth == 0:
            if _controller is None:
                import scipy.linalg  # noqa: F401  (load scipy's BLAS before looking for BLAS libraries)
                from threadpoolctl import ThreadpoolController

                _controller = ThreadpoolController()
            _limiter = _controller.limit(limits=1, user_api="blas")
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                _limiter.restore_original_limits()
                _limiter = None
