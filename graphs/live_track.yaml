# The live loop: keep the end effector's IR sensor at a set distance from a target (a plate above).
#   sensor.in (distance, positions) -> integral bend control -> real-time IK (the tendon commands
#   that tilt the relaxed spine's end plate to that bend, at the stiffness state's pretension: from
#   the physics IK tabulated once per robot and cached, refined by the physics in a worker process,
#   so a tick never waits for a solve) ->
#   actuator.winder (theta = dL / r -> steps) -> serial.out (targets, latest wins), a status line
#   every half second (core.format, core.throttle), a CSV time series in out/live_track.csv and
#   the link's events (lost, reconnected, board reset and positions restored...) in
#   out/live_track_events.csv.
#   flowgraph run graphs/live_track.yaml --device mock        (in-process mock board on a pty)
#   flowgraph run graphs/live_track.yaml --device sim         (the firmware in the AVR emulator)
#   flowgraph run graphs/live_track.yaml --device /dev/ttyACM0 --ticks 0
# Winder convention (as the mock board's): a positive step pays tendon out,
#   theta = dL / r_w, steps = theta / (2 pi) * steps_per_rev * microsteps.
flowgraph: 1
name: live_track
description: sensor.in -> keep a set distance by bending -> winder steps -> serial.out, with status and CSV log.
nodes:
  sense:
    type: sensor.in
    params: {device: mock, period_ms: 20, stale_after: 0.1}
  clock: {type: core.timer}
  bend:
    type: core.expression
    doc: >
      integral control of the bend angle (rad): the distance to the plate grows with the bend;
      a stale or out-of-range reading holds the bend
    params:
      expr: "clip(b + gain * (setpoint - (d if (d > 0 and not stale) else setpoint)), 0, max_bend)"
      setpoint: 0.32
      gain: 0.5
      max_bend: 0.5
    in: {d: sense.distance, stale: sense.stale, b: {from: bend.result, delay: 1, initial: 0.0}}
  spine: {type: tensegrity.spine, params: {n: 3, m: 3}}
  form:
    type: formfinding.adaptive_force_density
    params: {prestress: 1.0}
    in: {structure: spine.structure}
  pretension:
    type: core.value
    doc: >
      the stiffness state: all three tendons shortened together by this much (m); more is stiffer
      (see graphs/stiffness_states.yaml); 10 mm keeps every tendon taut over the bends used here
    params: {value: 0.01}
  robot:
    type: kinematics.robot
    params: {travel: [-0.05, 0.05]}
    in: {structure: form.result, pretension: pretension.value}
  yaw:
    type: core.expression
    doc: the controller's bend, toward tendon 1 (+x), as a yaw angle in degrees
    params: {expr: "degrees(b)"}
    in: {b: bend.result}
  ik:
    type: kinematics.realtime_ik
    doc: >
      the tendon commands that tilt the relaxed spine's end plate to that yaw, within the tick: the
      workspace (tilt up to 30 deg, past max_bend) is tabulated by the physics IK on the first run
      (a few seconds, then cached); the physics refines the answer in the background
    params: {max_tilt: 30}
    in: {robot: robot.robot, alpha: yaw.result, beta: zero.value}
  zero: {type: core.value, params: {value: 0.0}}
  winder:
    type: actuator.winder
    doc: winder steps from the tendon commands (theta = dL / r)
    params: {radius: 0.01, steps_per_rev: 200, microsteps: 16, travel: [-0.05, 0.05]}
    in: {dL: ik.dL}
  out:
    type: serial.out
    params: {device: mock, watchdog_ms: 1000}
    in: {steps: winder.steps}
  latency_ms: {type: core.expression, params: {expr: "lat * 1000"}, in: {lat: out.latency}}
  status_text:
    type: core.format
    params: {template: "{rate:.0f} commands/s, latency {latency:.2f} ms, {errors} errors, distance {distance:.3f} m"}
    in: {rate: out.rate, latency: latency_ms.result, errors: out.errors, distance: sense.distance}
  status_every: {type: core.throttle, doc: a status line every half second, params: {interval: 0.5}, in: {value: status_text.text}}
  status: {type: core.print, params: {label: link}, in: {value: status_every.result}}
  row:
    type: core.expression
    params: {expr: "[t, p[0], p[1], p[2], b, pre, sp, d, lat]", sp: 0.32}
    in: {t: clock.elapsed, p: sense.positions, b: bend.result, pre: pretension.value, d: sense.distance,
         lat: out.latency}
  log:
    type: core.csv_write
    params: {path: out/live_track.csv, header: [t, p0, p1, p2, bend, pretension, setpoint, distance, latency], overwrite: true}
    in: {values: row.result}
  events:
    type: core.csv_write
    doc: the link's events (losses, reconnects, board resets, restores), a row each time some arrive
    params: {path: out/live_track_events.csv, header: [time, events, event], overwrite: true}
    in: {values: out.event_row}
outputs: {distance: sense.distance, bend: bend.result, steps: winder.steps, dL: ik.dL, reachable: ik.reachable, state: out.state, errors: out.errors, rows: log.rows}
run: {ticks: 100, rate: 50}
# flowgraph studio graphs/live_track.yaml --device mock: the pretension's slider, the IK's pose in 3D
ui:
  sliders:
    pretension.value: {min: 0.0, max: 0.02, step: 0.0005}
  nodes:
    ik: {preview: true}
