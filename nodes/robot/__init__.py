"""``kinematics.*``, ``actuator.*``, ``analysis.*``: the tendon-driven robot as a physical model,
its kinematics and inverse kinematics, the winders, and strain and stiffness analysis."""
