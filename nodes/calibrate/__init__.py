"""``calibrate.*``: fitting the robot model's unknown parameters to recorded runs by least squares.
"""
