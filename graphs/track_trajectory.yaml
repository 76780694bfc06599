# Desired vs actual (the paper's "end-to-end mapping process from desired to actual trajectories
# allows for further adjustments, reducing deviations"): the arm follows a repeated circle of yaw and
# pitch; the measured trajectory is the forward model of the motor positions the board reports; the
# deviation by time is plotted as the authors plot pitch and yaw by time; and an online correction
# (iterative learning control, lap by lap) reduces it.
#   flowgraph run graphs/track_trajectory.yaml --device mock      (about 45 s: 9 laps of 4 s at 50 Hz)
#   flowgraph run graphs/track_trajectory.yaml --device sim       (the firmware in the AVR emulator)
# The known model error: the command path believes the winders' drums are 11 mm (winder_model), the
# board's are 10 mm (winder_true: how its reported steps become tendon lengths), so the arm bends 10 %
# less than asked; the motors' finite speed adds a lag.  Lap 0 runs uncorrected (the deviation
# before); from lap 1 the correction learns.  Writes out/track_trajectory.png and .csv.
# The simulated boards' arm is the constant-curvature model (nodes/live/world.py), so the forward
# and inverse models here are kinematics.constant_curvature with its dimensions; on the real robot
# use kinematics.forward and kinematics.realtime_ik (the physics) in their place.
flowgraph: 1
name: track_trajectory
description: A repeated circle of yaw and pitch, its deviation by time, and iterative learning control reducing it.
nodes:
  clock: {type: core.timer}
  path:
    type: trajectory.path
    params: {shape: circle, amplitude: 12, period: 4, center: [0, 0], repeat: true, laps: 9, interpolation: cubic}
    in: {time: clock.elapsed}
  correct:
    type: control.correct
    doc: learning control over laps; its measurement is the previous tick's (the delay-1 wires)
    params: {method: learning, learning_gain: 0.7, bins: 100, engage_lap: 1, max_correction: 10, q_cutoff: 8}
    in:
      desired_yaw: path.yaw
      desired_pitch: path.pitch
      actual_yaw: {from: actual.alpha, delay: 1, initial: null}
      actual_pitch: {from: actual.beta, delay: 1, initial: null}
      time: clock.elapsed
      lap: path.lap
      phase: path.phase
      hold: settling.result
  settling:
    type: core.expression
    doc: learn nothing from a stale report, nor from the first second (the arm moving out from home to the path)
    params: {expr: "stale or t < 1.0"}
    in: {stale: sense.stale, t: clock.elapsed}
  ik:
    type: kinematics.constant_curvature
    doc: the tendon length changes for the corrected yaw and pitch (the simulated arm's model)
    params: {mode: angles, length: 0.15, tendon_radius: 0.05}
    in: {alpha: correct.yaw, beta: correct.pitch}
  pretension: {type: core.value, doc: "the stiffness state: a common shortening (m)", params: {value: 0.01}}
  command:
    type: core.expression
    params: {expr: "d - pre"}
    in: {d: ik.dL, pre: pretension.value}
  winder_model:
    type: actuator.winder
    doc: "the command path's belief about the drums, 11 mm (wrong by 10 %: the known model error)"
    params: {radius: 0.011, travel: [-0.05, 0.05]}
    in: {dL: command.result}
  out:
    type: serial.out
    params: {device: mock, watchdog_ms: 1000}
    in: {steps: winder_model.steps}
  sense:
    type: sensor.in
    params: {device: mock, period_ms: 20, stale_after: 0.1}
  winder_true:
    type: actuator.winder
    doc: the reported motor positions as tendon lengths, with the drums the board really has (10 mm)
    params: {mode: to_length, radius: 0.01}
    in: {steps: sense.positions}
  actual:
    type: kinematics.constant_curvature
    doc: the measured trajectory, the forward model of the measured positions (extensible arc)
    params: {mode: tendons, length: 0.15, tendon_radius: 0.05, extensible: true}
    in: {dL: winder_true.dL}
  deviation:
    type: trajectory.deviation
    params: {path: out/track_trajectory, csv: out/track_trajectory.csv, delay: 1,
             title: "Desired vs actual yaw and pitch, with learning control from lap 1"}
    in:
      time: clock.elapsed
      desired_yaw: path.yaw
      desired_pitch: path.pitch
      actual_yaw: actual.alpha
      actual_pitch: actual.beta
      lap: path.lap
      command_yaw: correct.yaw
      command_pitch: correct.pitch
  lap_end: {type: core.throttle, params: {interval: 4.0}, in: {value: correct.report}}
  report: {type: core.print, params: {label: correction}, in: {value: lap_end.result}}
outputs:
  rms_before: correct.rms_before
  rms_after: correct.rms_after
  lap_rms: correct.lap_rms
  rms: deviation.rms
  figure: deviation.files
  state: out.state
run: {ticks: 1800, rate: 50}
