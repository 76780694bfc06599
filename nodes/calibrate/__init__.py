"""``calibrate.*``: fitting the robot model's unknown parameters to recorded runs by least squares.

One module per idea:

* :mod:`.log`: the recorded run, a CSV log of motor steps (or tendon lengths) and measured poses;
  errors name the file, line and column;
* :mod:`.model`: the parametrised forward model, steps -> tendon length changes (winder radius,
  pretension, routing offsets of zero mean) -> the relaxed pose (cable and tendon EA), with its
  analytic Jacobian and warm-started solvers, and the calibrated robot it makes;
* :mod:`.fit`: least squares with bounds and a robust loss, standard errors and correlations from
  the Jacobian, the ill-conditioning warning, residuals before and after; the log fit and its table;
* :mod:`.range_fit`: the paper's measured range of motion as a target (pretensions, travel, tool
  offset from reach, working radius and angle of two stiffness states);
* :mod:`.figure`: measured vs model before and after, and the residuals;
* :mod:`.nodes`: ``calibrate.fit`` and ``calibrate.range_of_motion``;
* :mod:`.synthetic`: the synthetic log of ``graphs/calibrate.yaml``, made at known parameters
  (``python -m flowgraph_nodes.calibrate.synthetic`` rewrites it).
"""
