# Spatial exploration (the paper's "three-dimensional configuration map that distinguishes between
# unstructured and manipulatable areas"): the arm scans its workspace in a Lissajous pattern of yaw
# and pitch, first in the high stiffness state, then in the low one; each tick the pose (the
# forward model of the motor positions the board reports), the stiffness state, the IR distance
# and the temperature go into explore.map: a log-odds occupancy map of what the rays saw (free
# along each ray, occupied at its hit) and a configuration map per stiffness state (reachable, or
# blocked where the end effector came within contact distance of something).  Saved as
# out/explore.npz (run again with --set map.resume=true to go on exploring), out/explore.ply and
# .glb (the occupied voxels) and out/explore.png (the figure).
#   flowgraph run graphs/explore.yaml --device mock        (about 60 s at 50 Hz)
#   flowgraph run graphs/explore.yaml --device sim         (the firmware in the AVR emulator)
# The world is graphs/scenes/explore.yaml (a wall on the +x side, a shelf above, a block toward +y).
# The simulated boards' arm is the constant-curvature model (nodes/live/world.py), so the forward
# and inverse models here are kinematics.constant_curvature with its dimensions; on the real robot
# use kinematics.forward and kinematics.realtime_ik (the physics) in their place.
flowgraph: 1
name: explore
description: Scan the workspace at two stiffness states into an occupancy map and a configuration map, saved with a figure.
nodes:
  clock: {type: core.timer}
  scan:
    type: core.expression
    doc: >
      the scan: a Lissajous figure of yaw and pitch (periods 6.1 s and 4.3 s, 35 deg), high stiffness
      for the first 30 s, then low
    params:
      expr: "[a * sin(2 * pi * t / 6.1), a * sin(2 * pi * t / 4.3), hi if t < half else lo]"
      a: 32.0
      half: 30.0
      hi: 0.012
      lo: 0.003
    in: {t: clock.elapsed}
  yaw: {type: core.expression, params: {expr: "s[0]"}, in: {s: scan.result}}
  pitch: {type: core.expression, params: {expr: "s[1]"}, in: {s: scan.result}}
  pretension: {type: core.expression, doc: "the stiffness state: the tendons' common shortening (m)", params: {expr: "s[2]"}, in: {s: scan.result}}
  mm: {type: core.expression, params: {expr: "p * 1000"}, in: {p: pretension.result}}
  state: {type: core.format, doc: "the stiffness state's label", params: {template: "{p:.0f} mm pretension"}, in: {p: mm.result}}
  ik:
    type: kinematics.constant_curvature
    params: {mode: angles, length: 0.15, tendon_radius: 0.05}
    in: {alpha: yaw.result, beta: pitch.result}
  command: {type: core.expression, params: {expr: "d - pre"}, in: {d: ik.dL, pre: pretension.result}}
  winder:
    type: actuator.winder
    params: {radius: 0.01, travel: [-0.05, 0.05]}
    in: {dL: command.result}
  out:
    type: serial.out
    params: {device: mock, watchdog_ms: 1000, scene: scenes/explore.yaml}
    in: {steps: winder.steps}
  sense:
    type: sensor.in
    params: {device: mock, period_ms: 20, stale_after: 0.1, scene: scenes/explore.yaml}
  measured:
    type: actuator.winder
    doc: the reported motor positions as tendon lengths
    params: {mode: to_length, radius: 0.01}
    in: {steps: sense.positions}
  pose:
    type: kinematics.constant_curvature
    doc: "the forward model of the measured positions (an extensible arc): where the sensor is, and where it looks"
    params: {mode: tendons, length: 0.15, tendon_radius: 0.05, extensible: true}
    in: {dL: measured.dL}
  axis: {type: core.expression, doc: "the sensor's axis: the tip tangent", params: {expr: "[f[0][2], f[1][2], f[2][2]]"}, in: {f: pose.frame}}
  near:
    type: core.expression
    doc: "contact: the end effector within 12 cm of something (0 is the sensor's out of range)"
    params: {expr: "0 < d < 0.12"}
    in: {d: sense.distance}
  map:
    type: explore.map
    params: {path: out/explore, voxel: 0.01, bounds: [[-0.5, -0.5, 0.0], [0.5, 0.5, 0.6]], yaw_range: [-40, 40],
             pitch_range: [-40, 40], bin: 5, save_every: 1000, background: true, temperature_grid: true,
             title: "Spatial exploration: occupancy and configurations at two stiffness states"}
    in: {origin: pose.position, direction: axis.result, distance: sense.distance, temperature: sense.temperature,
         stale: sense.stale, stiffness: state.text, yaw: pose.alpha, pitch: pose.beta, contact: near.result}
  every: {type: core.throttle, params: {interval: 5.0}, in: {value: map.summary}}
  status: {type: core.print, params: {label: map}, in: {value: every.result}}
outputs:
  summary: map.summary
  occupied: map.occupied_count
  free: map.free_count
  files: map.files
  state: out.state
run: {ticks: 3000, rate: 50}
ui:
  sliders:
    scan.a: {min: 0.0, max: 40.0, step: 1.0}
  nodes:
    sense: {preview: true}
