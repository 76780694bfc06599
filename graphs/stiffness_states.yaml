# High vs low stiffness (the paper's "Adaptive Stiffness" result): the same spine in two tendon
# pretension states, each state's range of motion sampled through the physics, and its tangent
# stiffness at rest.  Prints the workspace table (with the paper's measured numbers beside it) and the
# stiffness comparison, and writes out/stiffness_states.png / .svg.
#   flowgraph run graphs/stiffness_states.yaml
#   flowgraph run graphs/stiffness_states.yaml --set high.pretension=0.04
# The spine: n = 3 with 7 layers 60 mm apart (about the paper's 310 mm reach when slack); tendons of
# 0.5 mm nylon (EA 500 N) on winders with 60 mm of travel either way.  Pretension shortens all three
# tendons together: it compresses the spine (shorter reach, stiffer) and uses up winder travel (less
# left to bend with).
flowgraph: 1
name: stiffness_states
description: Range of motion and stiffness of the spine in a high- and a low-pretension state, side by side.
nodes:
  spine: {type: tensegrity.spine, params: {n: 3, m: 7, radius: 0.05, layer_height: 0.06}}
  form:
    type: formfinding.adaptive_force_density
    params: {prestress: 1.0}
    in: {structure: spine.structure}
  low:
    type: kinematics.robot
    doc: tendons just taut (5 mm of pretension)
    params: {name: low stiffness, pretension: 0.005, travel: [-0.06, 0.06]}
    in: {structure: form.result}
  high:
    type: kinematics.robot
    doc: tendons pulled in by 45 mm together
    params: {name: high stiffness, pretension: 0.045, travel: [-0.06, 0.06]}
    in: {structure: form.result}
  ws_low: {type: analysis.workspace, params: {directions: 24, steps: 10}, in: {robot: low.robot}}
  ws_high: {type: analysis.workspace, params: {directions: 24, steps: 10}, in: {robot: high.robot}}
  range:
    type: analysis.compare_workspace
    in: {high: ws_high.workspace, low: ws_low.workspace}
  range_table: {type: core.print, params: {label: range of motion}, in: {value: range.table}}
  k_low: {type: analysis.stiffness, in: {robot: low.robot}}
  k_high: {type: analysis.stiffness, in: {robot: high.robot}}
  stiffness:
    type: analysis.compare_stiffness
    in: {a: k_high.report, b: k_low.report}
  stiffness_table: {type: core.print, params: {label: stiffness at rest}, in: {value: stiffness.table}}
  plot:
    type: plot.workspace
    params: {path: out/stiffness_states, formats: [png, svg], title: "Range of motion: high vs low stiffness"}
    in: {workspaces: range.workspaces}
outputs:
  reach_high: ws_high.reach
  reach_low: ws_low.reach
  radius_high: ws_high.radius
  radius_low: ws_low.radius
  angle_high: ws_high.angle
  angle_low: ws_low.angle
  ratios: range.ratios
  stiffness_ratio: stiffness.ratio
  figures: plot.files
run: {ticks: 1}
