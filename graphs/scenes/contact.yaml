# The contact scene (graphs/contact_adapt.yaml): a block beside the arm, toward +y, close enough that
# the arm's body meets it when it bends that way.  Base frame, metres (the arm's straight tip at 0.15 m).
scene: 1
ambient: 22.5
objects:
  - name: block
    box: [0.12, 0.06, 0.2]
    position: [0, 0.082, 0.2]
  - name: ceiling
    box: [0.8, 0.8, 0.02]
    position: [0, 0, 0.51]
