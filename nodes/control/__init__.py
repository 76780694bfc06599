"""``control.*`` and ``trajectory.*``: the paper's closed-loop behaviours: adaptive stiffness on contact, thermal
tracking, and desired-versus-actual trajectories with an online correction.

:mod:`.stiffness`: ``control.adaptive_stiffness``, contact (distance, tension mismatch) switches the pretension.
:mod:`.figures`: ``control.force_plot``, the force-over-time figure (tendon forces, contact shaded, pretension).
:mod:`.thermal`: ``control.thermal_track``, scan for the warmest (or a given temperature), centre it by extremum seeking.
:mod:`.trajectory`: ``trajectory.path`` (waypoints, CSV or shape by time) and ``trajectory.deviation`` (desired vs actual).
:mod:`.correction`: ``control.correct``, the command corrected online from the deviation (integral or P-type ILC).
:mod:`.trajectory_plot`: the yaw- and pitch-by-time figure, desired vs actual, with the deviation below.
"""
