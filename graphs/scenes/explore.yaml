# The exploration scene (graphs/explore.yaml, graphs/contact_adapt.yaml): what the simulated boards
# (mock, sim) sense around the arm.  Base frame, metres: z up the arm (its straight tip at 0.15 m,
# looking up), x toward tendon 0.  Rotations in degrees about x, then y, then z.
scene: 1
ambient: 22.5
objects:
  - name: wall            # a wall on the +x side, 20 cm from the axis
    box: [0.02, 0.8, 0.8]
    position: [0.21, 0, 0.4]
  - name: ceiling         # a shelf above, 50 cm up
    box: [0.8, 0.8, 0.02]
    position: [0, 0, 0.51]
  - name: block           # a block toward +y, that the end effector comes close to when it bends that way
    box: [0.1, 0.04, 0.1]
    position: [0, 0.09, 0.2]
