# What `proto-probe replay` (and the mock `sim --from`) needs beyond the profile's parameter groups, as data.
#
# rules: replay's own rules (id, severity, side, section, description), as in certify.yaml.
# live:  per reply command word, the fields that a controller fills from its clock, its encoder
#        or the moving belt: they differ between any two runs and are never compared.  The
#        parameter groups' live and taught fields (profile.yaml) are masked too (read from there, not
#        repeated here).
# derived: fields computed from live samples: masked while the last command touching the
#        conveyor's group was one of `after` (the value then depends on when the samples were
#        taken); after one of `reset_by` they are stored values again and compared.  A copy
#        (profile.yaml parameters.copy) carries the source conveyor's state to the destination.

profile: rtl-22.07

rules:
  - {id: REPLAY-DIFF, severity: error, side: controller, section: replay (docs/replay.md),
     description: "each reply of the replayed session equals the recorded one (live fields masked, numbers by the numeric policy); a missing, extra or re-worded reply is a difference"}
  - {id: REPLAY-CONN, severity: error, side: controller, section: replay (docs/replay.md),
     description: "the target accepts every recorded connection and keeps it open as long as the recorded controller did"}

live:
  0x4803: [conveyor.encoderValue, conveyor.speed]
  0x4808: [conveyor.encoderValue, conveyor.speed]
  # the encoder value when the calibration point was recorded (behavior.md: "from the encoder")
  0x4813: [encodorValue]
  # the sensor calibration samples: encoder values, turns and times when they were taken
  0x4819: [sensorCalibration.IO_encodorValue, sensorCalibration.IO_encodorCircles, sensorCalibration.IO_time,
           sensorCalibration.calib_encodorValue, sensorCalibration.calib_encodorCircles, sensorCalibration.calib_time]

derived:
  # 0x4822 computes the sensor position from the samples (the belt moved between them by the
  # encoder's count): not predictable; 0x4823 sets it by hand, 0x4836 resets it
  - {reply: 0x4817, fields: [sensorPos, sensorPosDeg], after: [0x4822], reset_by: [0x4823, 0x4836, 0x4820]}

# Fields taken from the robot's current pose (calibration points, grab pose, taught limits, the
# samples' positions, and what is computed from them): the same firmware gives other values when
# the robot stands elsewhere.  Compared by default (a bench replaying its own recordings holds the
# robot where it was); masked with `replay --mask-poses` for a recording made at another site.
# The rule engine still judges them on the new session (WF-POSITION-PERSIST, STATE-DEG-RAD, ...).
pose:
  live:
    0x4813: [posX, posY]
    0x481D: [grabGesture, grabGestureDeg]
    0x4834: [value]
    0x483E: [pos, posDeg]
    0x4819: [sensorCalibration.calib_X, sensorCalibration.calib_Y]
  derived:
    - {reply: 0x480F, fields: [userFrame, userFrameDeg], after: [0x4810], reset_by: [0x4836]}
    - {reply: 0x483C, fields: [pos, posDeg], after: [0x483D], reset_by: [0x483A, 0x4836]}
    - {reply: 0x4817, fields: [sensorPos, sensorPosDeg], after: [0x4822], reset_by: [0x4823, 0x4836, 0x4820]}
