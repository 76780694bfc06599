# Thermal tracking (the paper: "by entering the thermal property of the target, the proposed robot can
# track the objective"): the end effector's IR thermometer (an MLX90614, one object temperature over a
# 90 deg field of view) scans the workspace in a spiral, goes to the warmest place it saw, and keeps the
# warm target centred by a small circular dither and the gradient of the reading.
#   flowgraph run graphs/thermal_track.yaml --device mock     (30 s at 50 Hz)
#   flowgraph run graphs/thermal_track.yaml --device sim      (the firmware reads the emulated MLX90614 over I2C)
#   flowgraph run graphs/thermal_track.yaml --set track.target_temperature=40   (the region nearest 40 degC)
# The world is graphs/scenes/thermal.yaml: a 70 degC lamp (a 14 cm sphere) off to one side under a ceiling.
# off_axis is the angle between the thermometer's axis and the direction to the lamp's centre, from the
# forward model of the measured positions: how well the target is centred.
# The simulated boards' arm is the constant-curvature model (nodes/live/world.py), so the forward and
# inverse models here are kinematics.constant_curvature with its dimensions; on the real robot use
# kinematics.forward and kinematics.realtime_ik (the physics) in their place.
flowgraph: 1
name: thermal_track
description: Scan for the warmest target with the IR thermometer, then keep it centred.
nodes:
  clock: {type: core.timer}
  sense:
    type: sensor.in
    params: {device: mock, period_ms: 20, stale_after: 0.1, scene: scenes/thermal.yaml}
  measured:
    type: actuator.winder
    params: {mode: to_length, radius: 0.01}
    in: {steps: sense.positions}
  pose:
    type: kinematics.constant_curvature
    doc: "the forward model of the measured positions: the yaw and pitch reached, where the sensor is"
    params: {mode: tendons, length: 0.15, tendon_radius: 0.05, extensible: true}
    in: {dL: measured.dL}
  track:
    type: control.thermal_track
    params: {yaw_range: [-35, 35], pitch_range: [-35, 35], pattern: spiral, step: 12, speed: 25, dither: 4,
             period: 1.0, gain: 0.8}
    in: {temperature: sense.temperature, yaw: pose.alpha, pitch: pose.beta, stale: sense.stale, time: clock.elapsed}
  ik:
    type: kinematics.constant_curvature
    params: {mode: angles, length: 0.15, tendon_radius: 0.05}
    in: {alpha: track.yaw_command, beta: track.pitch_command}
  pretension: {type: core.value, doc: "the stiffness state: the tendons' common shortening (m)", params: {value: 0.01}}
  command: {type: core.expression, params: {expr: "d - pre"}, in: {d: ik.dL, pre: pretension.value}}
  winder:
    type: actuator.winder
    params: {radius: 0.01, travel: [-0.05, 0.05]}
    in: {dL: command.result}
  out:
    type: serial.out
    params: {device: mock, watchdog_ms: 1000, scene: scenes/thermal.yaml}
    in: {steps: winder.steps}
  off_axis:
    type: core.expression
    doc: the angle (deg) between the thermometer's axis (the tip tangent) and the direction to the lamp's centre
    params:
      expr: "degrees(acos(clip((f[0][2] * (lx - p[0]) + f[1][2] * (ly - p[1]) + f[2][2] * (lz - p[2])) / sqrt((lx - p[0]) ** 2 + (ly - p[1]) ** 2 + (lz - p[2]) ** 2), -1, 1)))"
      lx: 0.09
      ly: 0.06
      lz: 0.34
    in: {f: pose.frame, p: pose.position}
  figure:
    type: control.thermal_plot
    doc: the README's tracking figure (the readings over the pose reached, temperature and off-axis angle by time)
    params: {path: out/thermal_track, title: "Thermal tracking: scan, approach and track the lamp", every: 5,
             background: true}
    in: {time: clock.elapsed, yaw: pose.alpha, pitch: pose.beta, temperature: sense.temperature, mode: track.mode,
         off_axis: off_axis.result}
  status_text:
    type: core.format
    params: {template: "{mode}: {t:.2f} degC, {off:.1f} deg off the lamp"}
    in: {mode: track.mode, t: sense.temperature, off: off_axis.result}
  status_every: {type: core.throttle, params: {interval: 1.0}, in: {value: status_text.text}}
  status: {type: core.print, params: {label: thermal}, in: {value: status_every.result}}
outputs:
  mode: track.mode
  best: track.best
  off_axis: off_axis.result
  temperature: sense.temperature
  scans: track.scans
  state: out.state
  figure: figure.files
run: {ticks: 1500, rate: 50}
