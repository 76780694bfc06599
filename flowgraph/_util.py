"""Small helpers shared by the engine's modules."""
from __future__ import annotations

import gc
from contextlib import contextmanager
from typing import Iterator


@contextmanager
def gc_paused() -> Iterator[None]:
    """Pause the cyclic garbage collector while building large graphs.

    Building a graph allocates many small objects and no garbage cycles; with the
    collector running, its repeated full scans made a 100,000-node graph build
    about three times slower.
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
