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
