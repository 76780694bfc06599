"""``kinematics.*``, ``actuator.*``, ``analysis.*``: the tendon-driven robot as a physical model,
its kinematics and inverse kinematics, the winders, and strain and stiffness analysis.

Modules, from the value up: ``model`` (the immutable :class:`TendonRobot` and its pose geometry),
``equilibrium`` (warm-started equilibria, their linearisation, and the per-node ``SolverCache``),
``ik`` (the simulated inverse kinematics), ``curvature`` and ``learned`` (the constant-curvature
and model-free kinematics), and the nodes: ``kinematics``, ``actuator``, ``analysis``.
"""
