# How pretension and winder travel shape the spine's range of motion: the spine of
# stiffness_states.yaml swept over a 3 x 3 grid (pretension x travel), each point's workspace sampled
# coarsely (8 directions x 4 steps: about a second a point).  The table has one row per point with its
# reach, working radius and largest tilt.
#   flowgraph sweep graphs/stiffness_study.yaml                      (every core; results/stiffness_study)
#   flowgraph sweep graphs/stiffness_study.yaml --executor serial --out /tmp/study
#   flowgraph sweep graphs/stiffness_study.yaml --resume              (after an interrupted run)
#   flowgraph run graphs/stiffness_study.yaml --set robot.pretension=0.02   (one point)
flowgraph: 1
name: stiffness_study
description: Range of motion of the spine over tendon pretension and winder travel (a flowgraph sweep).
nodes:
  spine: {type: tensegrity.spine, params: {n: 3, m: 7, radius: 0.05, layer_height: 0.06}}
  form:
    type: formfinding.adaptive_force_density
    params: {prestress: 1.0}
    in: {structure: spine.structure}
  robot:
    type: kinematics.robot
    params: {name: study, pretension: 0.005, travel: [-0.06, 0.06]}
    in: {structure: form.result}
  ws: {type: analysis.workspace, params: {directions: 8, steps: 4, progress: "off"}, in: {robot: robot.robot}}
outputs:
  reach: ws.reach
  radius: ws.radius
  angle: ws.angle
run: {ticks: 1}
sweep:
  grid: product
  params:
    robot.pretension: [0.005, 0.02, 0.045]
    robot.travel: [[-0.05, 0.05], [-0.06, 0.06], [-0.07, 0.07]]
  out: ../results/stiffness_study
