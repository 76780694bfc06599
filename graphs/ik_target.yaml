# Inverse kinematics, end to end: a target position for the end plate -> the three tendon commands
# that put the relaxed spine there (simulated IK: the static solver in the loop) -> winder angles
# theta = dL / r -> motor steps.  The constant-curvature model's answer for the same target is
# printed beside it, for comparison.
#   flowgraph run graphs/ik_target.yaml
#   flowgraph run graphs/ik_target.yaml --set target.value=[0.01,0.004,0.088]
flowgraph: 1
name: ik_target
description: A target position -> tendon lengths (simulated IK) -> winder angles -> motor steps, printed.
nodes:
  spine: {type: tensegrity.spine, params: {n: 3, m: 3}}
  form:
    type: formfinding.adaptive_force_density
    params: {prestress: 1.0}
    in: {structure: spine.structure}
  robot:
    type: kinematics.robot
    params: {pretension: 0.005, travel: [-0.03, 0.03]}
    in: {structure: form.result}
  target: {type: core.value, doc: "end plate centre (m, base frame)", params: {value: [0.008, 0.003, 0.085]}}
  ik:
    type: kinematics.simulated_ik
    params: {position_tolerance: 1.0e-5}
    in: {robot: robot.robot, target: target.value}
  winder:
    type: actuator.winder
    params: {radius: 0.01, steps_per_rev: 200, microsteps: 16, travel: [-0.03, 0.03]}
    in: {dL: ik.dL}
  cc:
    type: kinematics.constant_curvature
    doc: the textbook model for comparison (arc length = the spine's height, tendons 50 mm off the axis)
    params: {mode: target, length: 0.0924, tendon_radius: 0.05, extensible: true}
    in: {target: target.value}
  show_ik: {type: core.print, params: {label: simulated IK}, in: {value: ik.message}}
  dL_mm: {type: core.expression, params: {expr: "round(dL * 1000, 3)"}, in: {dL: ik.dL}}
  show_dL: {type: core.print, params: {label: tendon dL (mm)}, in: {value: dL_mm.result}}
  theta_deg: {type: core.expression, params: {expr: "round(degrees(th), 2)"}, in: {th: winder.theta}}
  show_theta: {type: core.print, params: {label: winder angles (deg)}, in: {value: theta_deg.result}}
  show_steps: {type: core.print, params: {label: motor steps}, in: {value: winder.steps}}
  cc_mm: {type: core.expression, params: {expr: "round(dL * 1000, 3)"}, in: {dL: cc.dL}}
  show_cc: {type: core.print, params: {label: constant-curvature dL (mm)}, in: {value: cc_mm.result}}
outputs:
  dL: ik.dL
  reachable: ik.reachable
  error: ik.error
  theta: winder.theta
  steps: winder.steps
  position: ik.position
  cc_dL: cc.dL
run: {ticks: 1}
