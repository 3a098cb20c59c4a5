# A jog scenario for `proto-probe sim --poses`: the poses an operator jogs the robot to before
# each sampling command (0x4811, 0x481A, 0x481E, 0x4833, 0x483D), in the order of a full
# commissioning: user frame, sensor, grab pose, tracking range, wait point.
# Each pose is [x, y, z, a, b, c]: mm, then Euler angles in radians (R = Rz(c) Ry(b) Rx(a)).
# Once used up, the robot keeps the last pose (repeat: true would start over).
repeat: false
poses:
  # user frame (0x4811 posNum 1, 2, 3): a piece on the belt, the same piece 300 mm downstream,
  # then a point across the belt; the belt runs at 15 degrees to the robot's x axis, 1 degree uphill
  - [520.0, -180.0, 35.0, 3.14159265359, 0.0, 0.0]
  - [809.733, -102.353, 40.236, 3.14159265359, 0.0, 0.0]
  - [474.118, -8.772, 38.0, 3.14159265359, 0.0, 0.0]
  # sensor calibration (0x481A twice): the trigger sample, then the robot touching the piece
  - [600.0, -150.0, 36.0, 3.14159265359, 0.0, 0.0]
  - [612.5, -146.7, 36.2, 3.14159265359, 0.0, 0.0]
  # grab pose (0x481E)
  - [640.0, -140.0, 52.0, 3.14159265359, 0.0, 0.261799387799]
  # tracking range (0x4833 types 1..7): the spec example's taught poses
  - [460.0, -0.0, 637.0, 3.14159265359, 0.0, 0.0]
  - [673.35714796311, 0.0, 636.999999229013, -3.14159265359, -0.00000000214, 0.0]
  - [673.357147430654, -18.08026880131, 637.000001461924, 3.141592653455, 0.000000005033, 0.000000000544]
  - [673.357149063614, 52.91952921137, 636.999998014958, -3.141592653427, 0.000000002068, -0.000000006378]
  - [673.357147022746, 52.919529050977, 624.778829506012, -3.141592653511, 0.000000000996, -0.000000006378]
  - [460.00000041421, 0.0, 653.669918424025, -3.14159265359, 0.000000009006, 0.0]
  - [504.163633239677, 0.0, 636.999998392068, -3.14159265359, 0.000000009404, 0.0]
  # wait point (0x483D): the spec example's
  - [679.543, -209.902, -25.272, 3.1415926, 0.0, 0.436454478601]
