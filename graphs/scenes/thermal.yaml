# The thermal tracking scene (graphs/thermal_track.yaml): a warm lamp hanging below the ceiling,
# off to one side, in a room at 22 degC.  The thermometer (MLX90614, 90 deg field of view) sees
# the lamp's share of its field; the tracker finds it and keeps it centred.
scene: 1
ambient: 22.0
objects:
  - name: ceiling
    box: [1.2, 1.2, 0.02]
    position: [0, 0, 0.56]
  - name: lamp            # 70 degC, its centre 0.34 m above the base, toward +x and +y
    sphere: 0.07
    position: [0.09, 0.06, 0.34]
    temperature: 70
