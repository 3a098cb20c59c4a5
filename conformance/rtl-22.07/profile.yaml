# Firmware profile RTL-22.07: the conveyor-tracking command words (0x4801-0x483F) of the
# NRC controller line, the user-frame calibration result 0x3C02 they reuse, the heartbeat and
# the error/warning pushes.  Source of truth: spec/conveyor-tracking-protocol.txt (the vendor's
# page, kept verbatim); wire facts from the project's wire-format notes.
#
# Per message:
#   command   command word
#   name      the spec's name, kept as the spec spells it (0x4812 RACK_... is the spec's typo)
#   kind      request | reply | push
#   replies   for a request: the reply command words that answer it ([] = no reply documented);
#             replies_by: {field: F, map: {value: reply}} when the reply depends on a request field
#   schema    file under schemas/ holding the payload's JSON Schema
#   section   the spec heading the message is documented under (for evidence in reports)
#   title     the spec's one-line description, translated
#   moves_robot  true for commands that move the robot (sent by certify only with --allow-motion)
#   conveyor_fields  request fields that name a conveyor id (default [conveyorID]); certify only
#             ever sends ids it was given
#   identity_fields  for a request: the fields that say which thing it is about (default: robot
#             and the conveyor_fields). A request leaving one out breaks its schema (REQUEST-SCHEMA);
#             leaving out any other documented field is a partial set (REQUEST-PARTIAL, a warning)
profile: rtl-22.07
description: NRC controller firmware RTL-22.07, conveyor tracking (0x48xx)
spec: spec/conveyor-tracking-protocol.txt
wire:
  sync: 0x4E66
  max_payload: 65535
  crc: crc32
ports: {pendant: 6000, host: 6001}
# the TCP ports the generated Wireshark dissector claims (`proto-probe dissector`): wire-format.md's
# connections (pendant, host, status service, file transfer); it finds frames on any other port by heuristic
wireshark_ports: [6000, 6001, 7000, 5000]
heartbeat:
  request: 0x7266
  reply: 0x7267
  field: time
  idle_timeout_s: 6.0      # the controller drops a connection silent for about this long
  client_interval_s: 1.5   # vendor clients heartbeat after 1-2 s of idle
reply_timeout_s: 2.0
identity:
  robot: {minimum: 1, maximum: 4}
  conveyorID: {minimum: 1, maximum: 9}

messages:
  - {command: 0x4801, name: TRACK_CONVEYOR_CONVEYORPARAM_SET, kind: request, replies: [],
     schema: rtl-22.07/0x4801.json, section: 传送带参数/设置传送带参数, title: set conveyor parameters}
  - {command: 0x4802, name: TRACK_CONVEYOR_CONVEYORPARAM_INQUIRE, kind: request, replies: [0x4803],
     schema: rtl-22.07/0x4802.json, section: 传送带参数/查询传送带参数, title: inquire conveyor parameters}
  - {command: 0x4803, name: TRACK_CONVEYOR_CONVEYORPARAM_RESPOND, kind: reply,
     schema: rtl-22.07/0x4803.json, section: 传送带参数/返回传送带参数, title: conveyor parameters}

  - {command: 0x4804, name: TRACK_CONVEYOR_POSCHECKPARAM_SET, kind: request, replies: [],
     schema: rtl-22.07/0x4804.json, section: 参数识别/设置参数识别, title: set workpiece identification parameters}
  - {command: 0x4805, name: TRACK_CONVEYOR_POSCHECKPARAM_INQUIRE, kind: request, replies: [0x4806],
     schema: rtl-22.07/0x4805.json, section: 参数识别/查询工件识别参数, title: inquire workpiece identification parameters}
  - {command: 0x4806, name: TRACK_CONVEYOR_POSCHECKPARAM_RESPOND, kind: reply,
     schema: rtl-22.07/0x4806.json, section: 参数识别/返回工件识别参数, title: workpiece identification parameters}

  - {command: 0x4807, name: TRACK_CONVEYOR_REALTIME_INQUIRE, kind: request, replies: [0x4808],
     schema: rtl-22.07/0x4807.json, section: 实时查询/实时查询编码器值和传送带速度, title: inquire live encoder value and belt speed}
  - {command: 0x4808, name: TRACK_CONVEYOR_REALTIME_RESPOND, kind: reply,
     schema: rtl-22.07/0x4808.json, section: 实时查询/响应实时查询, title: live encoder value and belt speed}

  - {command: 0x480E, name: TRACK_CONVEYOR_USERCOORD_INQUIRE, kind: request, replies: [0x480F],
     schema: rtl-22.07/0x480E.json, section: 传送带坐标系标定/查询用户坐标系, title: inquire user frame}
  - {command: 0x480F, name: TRACK_CONVEYOR_USERCOORD_RESPOND, kind: reply,
     schema: rtl-22.07/0x480F.json, section: 传送带坐标系标定/响应用户坐标系查询, title: user frame}
  - {command: 0x4810, name: TRACK_CONVEYOR_USERCOORD_CALCULATE, kind: request, replies: [0x3C02],
     schema: rtl-22.07/0x4810.json, section: 传送带坐标系标定/计算用户坐标系, title: calculate user frame from the 3 points}
  - {command: 0x4811, name: TRACK_CONVEYOR_USERCOORD_CALIBRATION, kind: request, replies: [],
     identity_fields: [robot, conveyorID, posNum],
     schema: rtl-22.07/0x4811.json, section: 传送带坐标系标定/标定取坐标, title: record calibration point posNum}
  - {command: 0x4812, name: RACK_CONVEYOR_CALIBRATION_INQUIRE, kind: request, replies: [0x4813],
     identity_fields: [robot, conveyorID, posNum],
     schema: rtl-22.07/0x4812.json, section: 传送带坐标系标定/查询已标定的点坐标, title: inquire a recorded calibration point,
     note: "the spec's name lacks the leading T (RACK_ for TRACK_); kept as documented"}
  - {command: 0x4813, name: TRACK_CONVEYOR_CALIBRATION_RESPOND, kind: reply,
     schema: rtl-22.07/0x4813.json, section: 传送带坐标系标定/返回标定的点坐标, title: a recorded calibration point}
  - {command: 0x4814, name: TRACK_CONVEYOR_CALIBRATION_CLEAR, kind: request, replies: [0x4813],
     identity_fields: [robot, conveyorID, posNum],
     schema: rtl-22.07/0x4814.json, section: 传送带坐标系标定/清空标定值, title: clear calibration point posNum}
  - {command: 0x4815, name: TRACK_CONVEYOR_CALIBRATION_CANCEL, kind: request, replies: [],
     schema: rtl-22.07/0x4815.json, section: 传送带坐标系标定/取消标定, title: cancel the calibration in progress}

  - {command: 0x4816, name: TRACK_CONVEYOR_SENSORPOS_INQUIRE, kind: request, replies: [0x4817],
     schema: rtl-22.07/0x4816.json, section: 传感器位置标定/传感器位置查询, title: inquire sensor position}
  - {command: 0x4817, name: TRACK_CONVEYOR_SENSORPOS_RESPOND, kind: reply,
     schema: rtl-22.07/0x4817.json, section: 传感器位置标定/响应传感器位置查询, title: sensor position}
  - {command: 0x4818, name: TRACK_CONVEYOR_SENSORPOS_CALIBRATION_INQUIRE, kind: request, replies: [0x4819],
     schema: rtl-22.07/0x4818.json, section: 传感器位置标定/传感器位置开始标定查询, title: inquire sensor calibration record}
  - {command: 0x4819, name: TRACK_CONVEYOR_SENSORPOS_CALIBRATION_RESPOND, kind: reply,
     schema: rtl-22.07/0x4819.json, section: 传感器位置标定/响应传感器位置标定参数查询, title: sensor calibration record}
  - {command: 0x481A, name: TRACK_CONVEYOR_SENSORPOS_CALIBRATE, kind: request, replies: [0x4819],
     schema: rtl-22.07/0x481A.json, section: 传感器位置标定/传感器位置参数标定, title: take a sensor calibration sample}
  - {command: 0x481C, name: TRACK_CONVEYOR_SENSOR_GRABGESTURE_INQUIRE, kind: request, replies: [0x481D],
     schema: rtl-22.07/0x481C.json, section: 传感器位置标定/传感器跟踪抓取姿态参数查询, title: inquire grab pose}
  - {command: 0x481D, name: TRACK_CONVEYOR_SENSOR_GRABGESTURE_RESPOND, kind: reply,
     schema: rtl-22.07/0x481D.json, section: 传感器位置标定/响应传感器跟踪抓取姿态查询, title: grab pose}
  - {command: 0x481E, name: TRACK_CONVEYOR_SENSOR_GRABGESTURE_CALIBRATE, kind: request, replies: [0x481D],
     schema: rtl-22.07/0x481E.json, section: 传感器位置标定/传感器跟踪抓取姿态标定, title: record grab pose from the current pose}
  - {command: 0x4820, name: TRACK_CONVEYOR_SENSORPOS_CALIBRATION_CLEAR, kind: request,
     replies_by: {field: type, map: {0: 0x4819, 1: 0x481D}},
     identity_fields: [robot, conveyorID, type],
     schema: rtl-22.07/0x4820.json, section: 传感器位置标定/清空标定值, title: clear sensor position (type 0) or grab pose (type 1)}
  - {command: 0x4821, name: TRACK_CONVEYOR_SENSORPOS_CALIBRATION_CANCEL, kind: request, replies: [],
     schema: rtl-22.07/0x4821.json, section: 传感器位置标定/取消标定, title: cancel the sensor calibration in progress}
  - {command: 0x4822, name: TRACK_CONVEYOR_SENSORPOS_CALCULATE, kind: request, replies: [],
     schema: rtl-22.07/0x4822.json, section: 传感器位置标定/计算传感器位置, title: calculate sensor position (documented no reply)}
  - {command: 0x4823, name: TRACK_CONVEYOR_SENSORPOS_SET, kind: request, replies: [],
     schema: rtl-22.07/0x4823.json, section: 传感器位置标定/手动设置传感器位置坐标, title: set the sensor position by hand}

  - {command: 0x4830, name: TRACK_CONVEYOR_POSITION_SET, kind: request, replies: [],
     schema: rtl-22.07/0x4830.json, section: 传送带跟踪位置参数/设置传送带跟踪位置参数, title: set tracking range}
  - {command: 0x4831, name: TRACK_CONVEYOR_POSITION_INQUIRE, kind: request, replies: [0x4832],
     schema: rtl-22.07/0x4831.json, section: 传送带跟踪位置参数/查询传送带跟踪位置参数, title: inquire tracking range}
  - {command: 0x4832, name: TRACK_CONVEYOR_POSITION_RESPOND, kind: reply,
     schema: rtl-22.07/0x4832.json, section: 传送带跟踪位置参数/返回传送带跟踪位置参数, title: tracking range with taught poses}
  - {command: 0x4833, name: TRACK_CONVEYOR_POSITION_CALIBRATION, kind: request, replies: [0x4834],
     identity_fields: [robot, conveyorID, type],
     schema: rtl-22.07/0x4833.json, section: 传送带跟踪位置参数/标定位置, title: teach one tracking limit from the current pose}
  - {command: 0x4834, name: TRACK_CONVEYOR_POSITION_CALIBRATION_RESPOND, kind: reply,
     schema: rtl-22.07/0x4834.json, section: 传送带跟踪位置参数/返回标定位置, title: taught limit value}
  - {command: 0x4837, name: TRACK_CONVEYOR_POSITION_TO_MOVE, kind: request, replies: [], moves_robot: true,
     identity_fields: [robot, conveyorID, type],
     schema: rtl-22.07/0x4837.json, section: 传送带跟踪位置参数/运动到指定的位置, title: move the robot to a taught pose}

  - {command: 0x4835, name: TRACK_CONVEYOR_PARAM_COPY, kind: request, replies: [],
     conveyor_fields: [srcConveyorID, dstConveyorID],
     schema: rtl-22.07/0x4835.json, section: 传送带参数管理/复制传送带参数, title: copy all parameters of one conveyor to another}
  - {command: 0x4836, name: TRACK_CONVEYOR_PARAM_CLEAR, kind: request, replies: [],
     schema: rtl-22.07/0x4836.json, section: 传送带参数管理/清空传送带参数, title: reset all parameters of a conveyor}

  - {command: 0x483A, name: TRACK_CONVEYOR_WAITPOINT_SET, kind: request, replies: [],
     schema: rtl-22.07/0x483A.json, section: 等待点/设置保存等待点, title: set wait point}
  - {command: 0x483B, name: TRACK_CONVEYOR_WAITPOINT_INQUIRE, kind: request, replies: [0x483C],
     schema: rtl-22.07/0x483B.json, section: 等待点/查询等待点, title: inquire wait point}
  - {command: 0x483C, name: TRACK_CONVEYOR_WAITPOINT_RESPOND, kind: reply,
     schema: rtl-22.07/0x483C.json, section: 等待点/响应查询, title: wait point}
  - {command: 0x483D, name: TRACK_CONVEYOR_WAITPOINT_CALIBRATE, kind: request, replies: [0x483E],
     schema: rtl-22.07/0x483D.json, section: 等待点/标定等待点, title: record the wait point from the current pose}
  - {command: 0x483E, name: TRACK_CONVEYOR_WAITPOINT_CALIBRATE_RESPOND, kind: reply,
     schema: rtl-22.07/0x483E.json, section: 等待点/响应标定, title: recorded wait point}
  - {command: 0x483F, name: TRACK_CONVEYOR_WAITPOINT_CALIBRATE_MOVE, kind: request, replies: [], moves_robot: true,
     schema: rtl-22.07/0x483F.json, section: 等待点/运动到等待点, title: move the robot to the wait point}

  # Outside the conveyor page, named by it or by the wire-format notes.
  - {command: 0x3C02, name: USERCALIBRATION_RESULT, kind: reply,
     schema: rtl-22.07/0x3C02.json, section: 传送带坐标系标定/计算用户坐标系, title: user-frame calibration result}
  - {command: 0x7266, name: HEARTBEAT, kind: request, replies: [0x7267],
     identity_fields: [time],
     schema: rtl-22.07/0x7266.json, section: wire-format/heartbeat, title: heartbeat (client, epoch ms)}
  - {command: 0x7267, name: HEARTBEAT_RESPOND, kind: reply,
     schema: rtl-22.07/0x7267.json, section: wire-format/heartbeat, title: heartbeat answer, same time echoed}
  - {command: 0x2B03, name: ERROR_CODE, kind: push,
     schema: rtl-22.07/0x2B03.json, section: wire-format/replies-and-errors, title: error push (payload not documented)}
  - {command: 0x2B04, name: WARNING_CODE, kind: push,
     schema: rtl-22.07/0x2B04.json, section: wire-format/replies-and-errors, title: warning push (payload not documented)}

# What the controller stores per (robot, conveyorID): the one declaration of its parameter groups,
# read by check's STATE-* rules and by certify's expected-state model (src/proto_probe/check/
# parameters.py loads it).  `copy` copies every parameter group of src to dst, `clear` resets them;
# numbers read back equal what was written within max(abs, rel * magnitude) (`tolerance`, the one
# tolerance of stored numbers: controllers may store doubles as floats).  Per group:
#   set          the request that stores it (none: only read back, never set)
#   inquire      the request that reads it back; reply: its answer
#   fields       the reply's top-level fields that hold it
#   live         values that change on their own: never compared
#   degrees      fields that are the degree twin of a radian field: STATE-DEG-RAD judges them
#                against it, so check's state rules compare the radian values only; certify's
#                model, which sends both twins from its own values, compares them too
#   taught       where poses taught by 0x4833 land once 0x4830 persists them: a set alone does not
#                say what they hold; check's state rules leave them to WF-POSITION-PERSIST,
#                certify's model predicts them from its own teaching, but not after a copy or a
#                clear (whether those carry taught poses is not documented)
#   parameter    one of the conveyor's parameters, copied by `copy` and reset by `clear`; check's
#                state rules judge these groups, certify's model also follows the others
#   changed_by   requests that change it in a way none of its requests predicts (calculated from
#                the pose or from calibration samples, or cleared): unknown until read again
#   answered_by  of those, the ones whose own reply carries the new values (the fields listed):
#                certify's model takes them from it, check's state rules wait for the next inquiry
#   key          a request field selecting one of several records of the group (posNum)
parameters:
  copy: {command: 0x4835, src: srcConveyorID, dst: dstConveyorID}
  clear: 0x4836
  tolerance: {abs: 1.0e-6, rel: 1.0e-6}
  groups:
    # live: the encoder counts on its own; real controllers measure the belt speed while
    # posRecordMode is 0 (encoder)
    conveyor: {set: 0x4801, inquire: 0x4802, reply: 0x4803, fields: [compensation, conveyor, track],
               live: [conveyor.encoderValue, conveyor.speed], parameter: true}
    identification: {set: 0x4804, inquire: 0x4805, reply: 0x4806, fields: [detectSrc, identification],
                     parameter: true}
    # 0x4822 calculates it from the calibration samples, 0x4820 clears it
    sensor: {set: 0x4823, inquire: 0x4816, reply: 0x4817, fields: [sensorPos, sensorPosDeg],
             degrees: [sensorPosDeg], parameter: true, changed_by: [0x4822, 0x4820]}
    range: {set: 0x4830, inquire: 0x4831, reply: 0x4832, fields: [position], taught: [position.posToMove],
            parameter: true}
    # 0x483D records it from the robot's current pose
    waitpoint: {set: 0x483A, inquire: 0x483B, reply: 0x483C, fields: [delayDetectTime, isWait, pos, posDeg],
                degrees: [posDeg], parameter: true, changed_by: [0x483D], answered_by: {0x483D: [pos, posDeg]}}
    userframe: {inquire: 0x480E, reply: 0x480F, fields: [userCoord, userFrame, userFrameDeg], degrees: [userFrameDeg],
                changed_by: [0x4801, 0x4810, 0x4836]}
    calpoint: {inquire: 0x4812, reply: 0x4813, key: posNum, fields: [posX, posY, encodorValue],
               changed_by: [0x4811, 0x4814, 0x4815, 0x4836]}
    sensorcal: {inquire: 0x4818, reply: 0x4819, fields: [sensorCalibration],
                changed_by: [0x481A, 0x4820, 0x4821, 0x4836], answered_by: {0x481A: [sensorCalibration]}}
    grab: {inquire: 0x481C, reply: 0x481D, fields: [grabGesture, grabGestureDeg], degrees: [grabGestureDeg],
           changed_by: [0x481E, 0x4820, 0x4836], answered_by: {0x481E: [grabGesture, grabGestureDeg]}}

# The workflows the spec names (behavior.md "Workflows"): the one declaration of their facts, read
# by check's workflow rules (rules.yaml: a rule's `workflow` parameter names one of these; its
# kind takes the keys it knows) and by certify's model and exploration (certify.yaml adds only
# what certify chooses to send).  src/proto_probe/check/workflows.py loads it.
workflows:
  # user-frame calibration: `record` records point `field`, `clear` clears one, `cancel` discards
  # all (behavior.md's reading); `calculate` answers `result`, whose status flag per point says
  # whether it is recorded; `readback` is the parameter group whose inquiry reads a point back
  # (its `xy` fields: the point's x and y)
  calibration: {record: 0x4811, clear: 0x4814, cancel: 0x4815, calculate: 0x4810, result: 0x3C02,
                field: posNum, points: {1: O, 2: X, 3: Y}, readback: calpoint, xy: [posX, posY]}
  # tracking-range teaching: `teach` of limit type `field` answers `taught_reply`, whose `value` is
  # the taught coordinate (`axis`: its index in a pose, x for types 1, 2 and 7, y for 3 and 4, z
  # for 5 and 6); the group's set persists it into the group's `taught` poses
  teach: {teach: 0x4833, taught_reply: 0x4834, group: range, field: type, value: value,
          axis: {1: 0, 2: 0, 7: 0, 3: 1, 4: 1, 5: 2, 6: 2}}
  # sensor position calibration applies only while workpieces are identified by a sensor: the
  # setting at `path` of parameter group `group` is `value`
  sensor_calibration: {steps: [0x4818, 0x481A, 0x481E, 0x4822, 0x4823], group: identification,
                       path: identification.type, value: 1, meaning: sensor identification}
  # 0x4837 moves to a taught pose and comes after a 0x4831 of the same robot and conveyor
  move_after_inquire: {request: 0x4837, prior: 0x4831}
