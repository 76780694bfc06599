# The paper's strain figure: strain eps = dL / L of each tendon (L1, L2, L3) and the mean strain of
# the saddle, vertical and diagonal cable groups over configurations (alpha, beta) = (yaw, pitch).
# Every configuration is solved by the simulated IK (the relaxed spine's end plate tilted to exactly
# that yaw and pitch, the tendons' mean command held at the stiffness state), warm-started from its
# neighbour.  Writes out/strain_sweep.csv and out/strain_sweep.png / .svg.
#   flowgraph run graphs/strain_sweep.yaml
#   flowgraph run graphs/strain_sweep.yaml --set sweep.alpha_range=[-30,30,25] --set sweep.beta_range=[-30,30,25]
flowgraph: 1
name: strain_sweep
description: Tendon and cable strain against yaw and pitch, through the physics; CSV and figure.
nodes:
  spine: {type: tensegrity.spine, params: {n: 3, m: 3}}
  form:
    type: formfinding.adaptive_force_density
    params: {prestress: 1.0}
    in: {structure: spine.structure}
  robot:
    type: kinematics.robot
    params: {pretension: 0.005, travel: [-0.05, 0.05]}
    in: {structure: form.result}
  sweep:
    type: analysis.strain_sweep
    params: {alpha_range: [-20, 20, 9], beta_range: [-20, 20, 9], members: groups, path: out/strain_sweep.csv}
    in: {robot: robot.robot}
  summary: {type: core.print, params: {label: strain sweep}, in: {value: sweep.summary}}
  plot:
    type: plot.strain
    params: {path: out/strain_sweep, formats: [png, svg], select: ["L*", saddle, vertical, diagonal],
             title: "Strain by configuration (eps = dL / L)"}
    in: {alpha: sweep.alpha, beta: sweep.beta, strains: sweep.strains, labels: sweep.labels}
outputs:
  csv: sweep.file
  figures: plot.files
run: {ticks: 1}
