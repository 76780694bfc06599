"""``explore.*``: the paper's spatial exploration: a 3D occupancy map of the workspace and a configuration map
per stiffness state, from the live time series (pose, stiffness, distance, temperature).
"""
