# The domain of valid input of firmware profile rtl-22.07: per request field, the values a
# controller can meaningfully hold, beyond what the schema (schemas/rtl-22.07/) allows.
#
# The schemas say what a request may carry; most numbers there are plain JSON numbers with no
# bound, because the spec page (spec/conveyor-tracking-protocol.txt) gives only "double" or "int".
# A controller keeps them in machine types with a physical meaning: an encoder count in an int64,
# an angle it converts to degrees for its *Deg twin, a length in millimetres of a workcell.  A
# value the schema allows but no controller can hold (an encoder limit of 2**70, an angle of
# 1e16 rad, a minimum above its maximum) gets an undocumented reaction: stored, clamped, ignored.
#
# So: certify's valid mode draws only from schema ∩ domain (and its edges: the bounds
# themselves, 0, integral numbers written as 5.0), and every error finding stands on input the
# controller had to accept.  Values outside the domain go to certify's robustness tier (its
# ROBUST-* rules are warnings), and after such a set both certify's model and check's STATE-*
# rules treat that group as unknown (learnt again from the next inquiry: "not checked").
#
# Where the spec gives no range, the domain is chosen narrow rather than wide: a narrower domain
# only costs coverage of inputs whose acceptance is doubtful, a wider one risks a false FAIL.
#
# Shape (domain.py loads and checks it; a typo'd command, path or key is an error at load):
#   kinds:      named field domains reused below
#   requests:   command word -> {fields: {path: kind | {kind?, keys...}}, ordered: [...]}
#     path      dotted, list indexes as numbers (pos.3), resolved against the command's schema
#     keys      minimum, maximum, exclusiveMinimum, exclusiveMaximum (inclusive unless exclusive),
#               integral (true: a whole number, as 5 or 5.0), degrees (true: a radian value whose
#               degree twin must be a finite double under x*180/pi and math.degrees alike),
#               pattern and maxLength (strings), what (words for messages)
#     ordered   {fields: [a, b, ...], strict: bool}: the values must not decrease along the list
#               (strict: must increase)

kinds:
  # behavior.md: encoder values are int64 quantities sent as JSON numbers (often 2147483647.0);
  # a number in JSON is read as a double by most controllers, which holds an integer exactly only
  # up to 2**53: beyond that, 2**53+1 reads back as 2**53.  Whole numbers, since a count has no
  # fraction (a firmware keeping int64 truncates 5.5 to 5 and reads back 5).
  encoder-count:
    what: an encoder count (int64, exact as a JSON double)
    integral: true
    minimum: -9007199254740992
    maximum: 9007199254740992
  # lengths and positions are millimetres (0x481D: 单位mm); a workcell spans metres: 1e6 mm
  # (1 km) is far beyond any reach and still leaves every product with a resolution finite
  length:
    what: a length in mm
    minimum: -1.0e+6
    maximum: 1.0e+6
  # Euler angles of a pose (直角坐标, 欧拉角弧度): every orientation has one within [-pi, pi]; the
  # spec's examples all lie there (0x483A 3.1415926, 0x4832 ±3.14159265359, which shows both
  # signs of pi kept).  A controller may normalise an angle beyond it to its equivalent and read
  # back another number, which the spec neither requires nor forbids: outside [-pi, pi] the
  # read-back is undetermined.  The degree twin (sensorPosDeg, posDeg) is then finite too.
  euler-angle:
    what: an Euler angle in radians
    minimum: -3.141592653589793
    maximum: 3.141592653589793
    degrees: true

requests:
  0x4801:
    fields:
      # the compensation is counted in encoder steps like the limits (spec examples 66 and 88)
      compensation.encoderVal: encoder-count
      # tracking compensation time: unit (ms or s) undocumented; a latency compensation is not
      # negative, and 1e6 (17 min in ms, 11 days in s) is beyond any use in either unit
      compensation.time: {what: a compensation time, minimum: 0, maximum: 1.0e+6}
      # counts per mm or mm per count (undocumented): either way a physical encoder and gearing
      # lie within 1e-6..1e6, and 0 (the vendor HMI's blank form) divides by zero
      conveyor.encoderResolution: {what: an encoder resolution, minimum: 1.0e-6, maximum: 1.0e+6}
      conveyor.minEncoderVal: encoder-count
      conveyor.maxEncoderVal: encoder-count
      # a belt speed (mm/s, or the controller's unit): not negative (direction is
      # encoderDirection's), 1e5 is 100 m/s
      conveyor.speed: {what: a belt speed, minimum: 0, maximum: 1.0e+5}
    ordered:
      # documented pair (编码器计数最小值/最大值): the counter wraps from max to min, so a range
      # holding at most one count is no range
      - {fields: [conveyor.minEncoderVal, conveyor.maxEncoderVal], strict: true}

  0x4804:
    fields:
      # a digital input number: 0 (the vendor HMI's default, no input) up to 4096, more inputs
      # than a controller with expansion modules has; a firmware checking it against its own IO
      # count may refuse a larger one
      detectSrc.DI_capturePos: {what: a digital input number, minimum: 0, maximum: 4096}
      # a vision process number (视觉工艺号), numbered like conveyorID (1-9); 0 is what a blank
      # form sends; 999 is more vision processes than any controller configures
      detectSrc.visionID: {what: a vision process number, minimum: 0, maximum: 999}
      # a global variable name: the spec's and the vendor HMI's examples (GB018, GA001) are G, a
      # type letter and three digits; any other string names no variable a controller has
      detectSrc.globalVar: {what: a global variable name, pattern: "G[A-Z][0-9]{3}", maxLength: 5}

  0x4823:
    fields:
      sensorPos.X: length
      sensorPos.Y: length
      sensorPos.Z: length
      sensorPos.A: euler-angle
      sensorPos.B: euler-angle
      sensorPos.C: euler-angle

  0x4830:
    fields:
      position.trackStartXPoint: length
      position.trackRangeXMax: length
      position.trackRangeYMin: length
      position.trackRangeYMax: length
      position.trackRangeZMin: length
      position.trackRangeZMax: length
      position.receLatestPos: length
    ordered:
      # documented pairs (跟踪范围Y最小/最大, Z最小/最大): a window of no width tracks nothing
      - {fields: [position.trackRangeYMin, position.trackRangeYMax], strict: true}
      - {fields: [position.trackRangeZMin, position.trackRangeZMax], strict: true}
      # inferred: tracking starts at trackStartXPoint and ends at trackRangeXMax along the belt
      # (x runs along it: user-frame point 2 is on the x axis), and the latest receive position
      # lies between; both spec examples (0x4830, 0x4832) show it, and a controller validating
      # its tracking window may refuse the opposite
      - {fields: [position.trackStartXPoint, position.trackRangeXMax], strict: true}
      - {fields: [position.trackStartXPoint, position.receLatestPos, position.trackRangeXMax]}

  0x483A:
    fields:
      # delayed detection time in seconds (延时检测时间(s)): not negative, at most a day
      delayDetectTime: {what: a delay in s, minimum: 0, maximum: 86400}
      pos.0: length
      pos.1: length
      pos.2: length
      pos.3: euler-angle
      pos.4: euler-angle
      pos.5: euler-angle

  0x7266:
    fields:
      # epoch milliseconds: the schema keeps it >= 0; a controller echoing it through a double
      # must get it back exactly
      time: {what: a time in epoch ms, integral: true, minimum: 0, maximum: 9007199254740992}
