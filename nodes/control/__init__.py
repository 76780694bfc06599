"""``control.*`` and ``trajectory.*``: the paper's closed-loop behaviours: adaptive stiffness on contact, thermal
tracking, and desired-versus-actual trajectories with an online correction.
"""
