# Model-free inverse kinematics (the paper's future work, after its companion repository): a
# polynomial transfer function (alpha, beta) -> (L1, L2, L3), fitted to the authors' 1,000 recorded
# Kangaroo simulations (nodes/robot/data, CC0), used as an IK node: a configuration -> tendon length changes
# -> winder angles -> steps.  Prints the fit report (held-out error against the linear map it replaces).
#   flowgraph run graphs/learned_ik.yaml
#   flowgraph run graphs/learned_ik.yaml --set ik.degree=5 --set yaw.value=-30
flowgraph: 1
name: learned_ik
description: Learned (alpha, beta) -> tendon length changes -> winder steps, with the model's held-out error.
nodes:
  yaw: {type: core.value, doc: "alpha (deg)", params: {value: 20.0}}
  pitch: {type: core.value, doc: "beta (deg)", params: {value: -10.0}}
  ik:
    type: kinematics.learned
    doc: the data's L are taken as millimetres (scale 0.001 m per unit)
    params: {degree: 3}
    in: {alpha: yaw.value, beta: pitch.value}
  report: {type: core.print, params: {label: learned model}, in: {value: ik.report}}
  winder:
    type: actuator.winder
    params: {radius: 0.01, steps_per_rev: 200, microsteps: 16, travel: [-0.08, 0.08]}
    in: {dL: ik.dL}
  dL_mm: {type: core.expression, params: {expr: "round(dL * 1000, 3)"}, in: {dL: ik.dL}}
  show_dL: {type: core.print, params: {label: tendon dL (mm)}, in: {value: dL_mm.result}}
  show_steps: {type: core.print, params: {label: motor steps}, in: {value: winder.steps}}
outputs:
  dL: ik.dL
  steps: winder.steps
  rmse_test: ik.rmse_test
  rmse_linear_map: ik.rmse_linear_map
run: {ticks: 1}
