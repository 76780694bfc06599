"""The ``sim://`` back-end: the real firmware in simavr, with the sensor feeder around it.

Design: the live package (``flowgraph_nodes.live``) opens devices by URL scheme from a registry
plugins extend (:mod:`flowgraph_nodes.live.backends`), and knows nothing of emulators.  This
module is such a plugin: ``pyproject.toml`` declares it in the entry-point group
``flowgraph.serial_backends`` (``sim = "flowgraph_firmware.sim.backend:SIM_BACKEND"``), and the
registry imports it the first time a ``sim://`` (or ``sim``) device is opened.

Why an installed package: ``firmware/`` installs as ``flowgraph_firmware`` through the same
package-dir mapping that installs ``nodes/`` as ``flowgraph_nodes``, so the harness, its feeder
and this back-end import by one name everywhere (the link, the tests, the benchmark), with no
``sys.path`` edits.  The harness builds the firmware and itself from the sources beside it, so
``sim://`` needs the source tree (an editable install, ``pip install -e .``); elsewhere
:func:`~.fgsim.missing` says so and the back-end refuses with that reason.

A device ``sim://NAME`` starts one emulated board per name (``sim://`` and ``sim`` are one).
Each board opens with a reset (an Uno resets when its port opens), so the link waits for its
banner before the handshake.
"""
from __future__ import annotations

from flowgraph_nodes.live.backends import Backend, Endpoint
from flowgraph_nodes.live.errors import BackendError
from flowgraph_nodes.live.scene import load_scene

from . import fgsim
from .feeder import SensorFeeder

__all__ = ["open_sim", "SIM_BACKEND"]


def open_sim(url: str, scene: str | None = None) -> Endpoint:
    """Start an emulated board and its sensor feeder (in ``scene``'s world, a scene file); the :class:`Endpoint` of its pty.

    Raises
    ------
    BackendError
        When the firmware or the harness cannot be built here (the reason says which tool is
        missing), or the emulator does not start.
    """
    world = load_scene(scene) if scene else None      # a bad scene file fails before anything starts
    why = fgsim.missing()
    if why:
        raise BackendError(f"device {url!r}: the firmware or the emulator harness cannot be built here: {why}; "
                           f"use --device mock")
    try:
        sim = fgsim.EmulatedBoard()
    except Exception as exc:   # HarnessError (build or start failed), OSError
        raise BackendError(f"device {url!r}: could not start the emulator: {type(exc).__name__}: {exc}") from exc
    sim.feeder = SensorFeeder(sim, scene=world).start()

    def close() -> None:
        sim.feeder.stop()
        sim.close()
    # located again at every (re)connect: a re-plugged emulated board has a new pty path
    return Endpoint(lambda: sim.pty, board=sim, close=close, resets_on_open=True)


#: what the entry point ``sim`` names
SIM_BACKEND = Backend("sim", open_sim, missing=fgsim.missing,
                      doc="the real firmware in simavr (firmware/sim), its sensors fed from the mock board's world",
                      takes_scene=True)
