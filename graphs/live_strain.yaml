# The strain figure, live: the spine's end plate is swept around a 15 deg cone (yaw and pitch from a
# timer), each tick's tendon commands and strains come from the real-time IK (the physics IK
# tabulated over the workspace on the first run and cached, refined by the physics in a worker
# process, so the tick never waits for a solve), and plot.strain in live mode keeps
# a rolling history of (alpha, beta, eps) and rewrites out/live_strain.png at most twice a second,
# drawing in a worker thread so the loop keeps its rate.
# Open the image in a viewer that reloads it to watch it fill in.
#   flowgraph run graphs/live_strain.yaml
#   flowgraph run graphs/live_strain.yaml --ticks 0          (until Ctrl-C)
flowgraph: 1
name: live_strain
description: Tendon strain against yaw and pitch, accumulated tick by tick, the figure rewritten live.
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
  clock: {type: core.timer}
  yaw: {type: core.expression, params: {expr: "15 * cos(2 * pi * t / 2)"}, in: {t: clock.elapsed}}
  pitch: {type: core.expression, params: {expr: "15 * sin(2 * pi * t / 2)"}, in: {t: clock.elapsed}}
  ik:
    type: kinematics.realtime_ik
    params: {max_tilt: 20}
    in: {robot: robot.robot, alpha: yaw.result, beta: pitch.result}
  plot:
    type: plot.strain
    params: {path: out/live_strain, formats: [png], live: true, background: true, min_interval: 0.5, history: 500,
             title: "Tendon strain, live"}
    in: {alpha: ik.target_alpha, beta: ik.target_beta, strains: ik.tendon_strains, labels: labels.value}
  labels: {type: core.value, params: {value: [L1, L2, L3]}}
outputs: {samples: plot.samples, figures: plot.files, reachable: ik.reachable}
run: {ticks: 50, rate: 25}
