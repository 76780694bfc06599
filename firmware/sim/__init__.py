"""The emulated board: the real firmware in simavr.

- :mod:`.fgsim`: the C harness's Python handle (:class:`~.fgsim.EmulatedBoard`), building both
  the firmware and the harness when needed;
- :mod:`.feeder`: the world around it (:class:`~.feeder.SensorFeeder` sets the analog inputs
  from the mock board's kinematics and obstacles);
- :mod:`.backend`: the ``sim://`` device back-end the live nodes open (an entry point).
"""
