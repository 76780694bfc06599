# Adaptive stiffness on contact (the paper: the robot "can conform to obstacles or environmental changes
# simply by adjusting its stiffness", its figure of applied force and movements over time): the arm bends
# toward a block again and again; control.adaptive_stiffness sees the contact and switches from the high
# stiffness state (12 mm pretension) to the low one (3 mm) to conform, then restores it once free.
# Contact evidence: the IR distance (a proximity below 12 cm) and the tendon tensions: those the motors'
# positions imply (the physics of the measured positions with goals.collide against the scene) against
# those the free model predicts for them.  The force-over-time figure (out/contact_adapt.png)
# shades the contacts; out/contact_adapt.csv logs each tick's decision.
#   flowgraph run graphs/contact_adapt.yaml --device mock     (24 s at 25 Hz)
#   flowgraph run graphs/contact_adapt.yaml --device sim
# The world is graphs/scenes/contact.yaml.  The simulated boards' arm is the constant-curvature model
# (nodes/live/world.py), so the commands come from kinematics.constant_curvature with its dimensions;
# the tensions come from the physics of a spine of about the same height (tensegrity.spine, 4 layers
# 50 mm apart).  On the real robot the measured tensions would come from load cells on the tendons.
flowgraph: 1
name: contact_adapt
description: Bend toward a block; switch to low stiffness on contact, restore high when free; forces over time.
nodes:
  clock: {type: core.timer}
  path:
    type: trajectory.path
    doc: pitch from 0 to 34 deg and back, every 6 s (toward the block at +y)
    params: {shape: sine, amplitude: 17, center: [0, 17], direction: 90, period: 6, repeat: true}
    in: {time: clock.elapsed}
  ik:
    type: kinematics.constant_curvature
    params: {mode: angles, length: 0.15, tendon_radius: 0.05}
    in: {alpha: path.yaw, beta: path.pitch}
  command:
    type: core.expression
    params: {expr: "d - pre"}
    in: {d: ik.dL, pre: {from: stiffness.pretension, delay: 1, initial: 0.012}}
  winder:
    type: actuator.winder
    params: {radius: 0.01, travel: [-0.05, 0.05]}
    in: {dL: command.result}
  out:
    type: serial.out
    params: {device: mock, watchdog_ms: 1000, scene: scenes/contact.yaml}
    in: {steps: winder.steps}
  sense:
    type: sensor.in
    params: {device: mock, period_ms: 20, stale_after: 0.15, scene: scenes/contact.yaml}
  measured:
    type: actuator.winder
    params: {mode: to_length, radius: 0.01}
    in: {steps: sense.positions}
  # the physics: a spine about the arm's height; one robot free, one meeting the scene
  spine: {type: tensegrity.spine, params: {n: 3, m: 4, radius: 0.05, layer_height: 0.05}}
  form: {type: formfinding.adaptive_force_density, params: {prestress: 1.0}, in: {structure: spine.structure}}
  world: {type: scene.load, params: {path: scenes/contact.yaml}}
  members: {type: goals.from_structure, in: {structure: form.result}}
  all_nodes: {type: core.value, doc: "every node of the spine (4 layers of 3, and 6 saddle nodes)", params: {value: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17]}}
  touch: {type: goals.collide, in: {indices: all_nodes.value, meshes: world.meshes}}
  with_scene: {type: goals.merge, in: {goals1: members.goals, goals2: touch.goal}}
  free_robot: {type: kinematics.robot, params: {travel: [-0.06, 0.06]}, in: {structure: form.result}}
  touching_robot: {type: kinematics.robot, params: {travel: [-0.06, 0.06]}, in: {structure: form.result, goals: with_scene.goals}}
  model: {type: kinematics.forward, doc: "the tensions the free model predicts for the measured positions", in: {robot: free_robot.robot, dL: measured.dL}}
  implied: {type: kinematics.forward, doc: "the tensions the motors' positions imply, meeting the scene", in: {robot: touching_robot.robot, dL: measured.dL}}
  stiffness:
    type: control.adaptive_stiffness
    params: {mode: conform, high: 0.012, low: 0.003, contact_distance: 0.12, release_distance: 0.15,
             tension_ratio: 0.25, enter_ticks: 3, release_ticks: 25, ramp: 0.02}
    in: {distance: sense.distance, stale: sense.stale, tensions_model: model.tensions,
         tensions_measured: implied.tensions, time: clock.elapsed}
  forces:
    type: control.force_plot
    params: {path: out/contact_adapt, title: "Tendon forces over time: contact and stiffness", every: 5.0, background: true}
    in: {history: stiffness.history}
  row:
    type: core.expression
    params: {expr: "[t, pre, c, d, m, s]"}
    in: {t: clock.elapsed, pre: stiffness.pretension, c: stiffness.contact, d: sense.distance, m: stiffness.mismatch,
         s: stiffness.switches}
  log:
    type: core.csv_write
    params: {path: out/contact_adapt.csv, header: [time, pretension, contact, distance, mismatch, switches], overwrite: true}
    in: {values: row.result}
  status_text:
    type: core.format
    params: {template: "{state} ({reason}): pretension {pre:.1f} mm, distance {d:.3f} m, tension mismatch {m:.2f}"}
    in: {state: stiffness.state, reason: stiffness.reason, pre: mm.result, d: sense.distance, m: stiffness.mismatch}
  mm: {type: core.expression, params: {expr: "p * 1000"}, in: {p: stiffness.pretension}}
  status_every: {type: core.throttle, params: {interval: 1.0}, in: {value: status_text.text}}
  status: {type: core.print, params: {label: stiffness}, in: {value: status_every.result}}
outputs:
  switches: stiffness.switches
  state: stiffness.state
  pretension: stiffness.pretension
  figure: forces.files
  rows: log.rows
  link: out.state
run: {ticks: 600, rate: 25}
