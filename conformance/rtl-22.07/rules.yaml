# Conformance rules of firmware profile RTL-22.07, as data.
#
# Each rule instantiates a rule kind (code: src/proto_probe/check/kinds/, `@rule_kind("...")`) with:
#   id           stable name (reports, tests and the certifier rely on it)
#   kind         the rule kind
#   severity     error: what the spec documents; warning: what is inferred or only observed
#   side         whose behaviour the rule judges (required): controller (replies, pushes, stored
#                state, connection handling), client (requests, workflow order), or sender
#                (bytes either side may send, the frame rules: the side that sent them)
#   section      where the rule comes from: a heading of spec/conveyor-tracking-protocol.txt,
#                or the project's notes (wire-format.md / behavior.md) and their section
#   messages     the command words the rule concerns ('all' = every message); the engine shows
#                the rule only these, and a kind refuses parameters naming a word not listed
#   description  what is checked, and the exact criterion of "not checked" for state rules
#   params       the kind's parameters
#
# "Not checked" (coverage `not_checked`) is never a failure: it counts cases a rule applies to
# but cannot decide from the capture, typically because the capture starts mid-session.
# Findings about what the client sent say "client sent ...": the client's fault, not the
# controller's, so a capture of an HMI can be checked too.

profile: rtl-22.07

# The STATE-* rules follow the parameter groups of the profile (profile.yaml `parameters`: groups,
# masked live fields, copy, clear and the tolerance of stored numbers), which certify's model
# follows too.

rules:
  # -- frame level ------------------------------------------------------------------------------
  - id: FRAME-SYNC
    kind: decode-error
    severity: error
    side: sender
    section: wire-format.md/Frame (sync 4E 66)
    messages: all
    description: >
      Every byte of both streams belongs to a frame starting with the sync bytes 4E 66; bytes
      skipped while hunting for sync are reported. Bytes before the first whole frame of a stream
      the capture joined mid-way (after a gap, or a connection whose opening is not in the
      capture) are not checked.
    params: {errors: [garbage]}

  - id: FRAME-LENGTH
    kind: decode-error
    severity: error
    side: sender
    section: wire-format.md/Frame (length)
    messages: all
    description: >
      A frame's length is within the profile's limit (65535) and the stream holds the whole
      frame. A frame cut off by the end of its stream fails once the stream is known to have
      ended (a close); cut off by the end of the capture, it is not checked.
    params: {errors: [length, truncated]}

  - id: FRAME-CRC
    kind: decode-error
    severity: error
    side: sender
    section: wire-format.md/Frame (crc)
    messages: all
    description: >
      Every frame's CRC-32 over length, command and payload matches. A reply arriving with a
      bad CRC also fails PAIR-REPLY for its request.
    params: {errors: [crc]}

  - id: FRAME-JSON
    kind: decode-error
    severity: error
    side: sender
    section: wire-format.md/Frame (payload)
    messages: all
    description: >
      Every non-empty payload is UTF-8 JSON text (strict JSON, no NaN or Infinity).
    params: {errors: [json, utf8]}

  - id: CONN-CLOSED-ON-MALFORMED
    kind: closed-on-malformed
    severity: warning
    side: controller
    section: wire-format.md/Replies and errors (reaction to a bad frame not documented)
    messages: all
    description: >
      After a malformed frame from the client (any decode error), the controller keeps the
      connection open: a close by the controller within window_s of it, before the client ended
      its side, is reported. The reaction is undocumented, so this is an observation.
    params: {window_s: 1.0}

  # -- schemas ----------------------------------------------------------------------------------
  - id: REQUEST-SCHEMA
    kind: request-schema
    severity: error
    side: client
    section: every request's spec section (schemas/rtl-22.07/0xNNNN.json)
    messages: all
    description: >
      Every request the client sent matches what its schema makes it get right: the types,
      ranges and enums of the fields it carries, and its identity fields (robot, the conveyor
      ids, and what the request is about: 0x4811/0x4812/0x4814 posNum, 0x4820/0x4833/0x4837
      type, 0x7266 time; profile.yaml identity_fields). Documented fields left out and
      undocumented fields added are REQUEST-PARTIAL's and REQUEST-UNDOCUMENTED-FIELD's. A
      failure is the client's fault.
  - id: REQUEST-PARTIAL
    kind: request-deviation
    severity: warning
    side: client
    section: every request's spec section (schemas/rtl-22.07/0xNNNN.json; the spec's examples carry every field)
    messages: all
    description: >
      Every request that matches its schema carries every documented field (a set of only some
      of them is a partial set). The spec shows full examples but does not say a set must carry
      every field, and the vendor's own HMI saves partial sets, so this is a client deviation.
      Conditional fields count only with their condition (0x4804 detectSrc: visionID for type
      0, DI_capturePos for 1, globalVar for 2). The STATE-* rules compare what a partial set
      carried. One finding per command word and set of fields left out; every such request
      counts as failed in the coverage.
    params: {kind: missing, once: true}
  - id: REQUEST-UNDOCUMENTED-FIELD
    kind: request-deviation
    severity: warning
    side: client
    section: every request's spec section (schemas/rtl-22.07/0xNNNN.json)
    messages: all
    description: >
      Every request that matches its schema carries only documented fields. The controller's
      reaction to an unknown field is undocumented (ignoring it is the likely one), so this is a
      client deviation; the STATE-* rules ignore undocumented fields. One finding per command
      word and set of undocumented fields; every such request counts as failed in the coverage.
    params: {kind: undocumented, once: true}
  - id: REQUEST-UNKNOWN
    kind: unknown-request
    severity: warning
    side: client
    section: conveyor-tracking-protocol.txt (the command words of the profile)
    messages: all
    description: >
      The client sends only the profile's requests: no unknown command words, no reply or push
      command words. A failure is the client's fault.

  - id: REPLY-SCHEMA
    kind: reply-schema
    severity: error
    side: controller
    section: every reply's spec section (schemas/rtl-22.07/0xNNNN.json)
    messages: all
    description: >
      Every reply and push from the controller matches its schema (open: extra fields allowed).

  - id: REPLY-EXTRA-FIELD
    kind: extra-fields
    severity: warning
    side: controller
    section: every reply's spec section (schemas/rtl-22.07/0xNNNN.json)
    messages: all
    description: >
      Replies carry only documented fields. One finding per command word and set of
      undocumented fields; every such reply counts as failed in the coverage.
    params: {once: true}

  # -- pairing ----------------------------------------------------------------------------------
  - id: PAIR-REPLY
    kind: reply-pairing
    severity: error
    side: controller
    section: behavior.md/Request -> reply
    messages: all
    description: >
      Every request the profile says is answered gets exactly its paired reply command (0x4820
      by its type) within the reply timeout (profile reply_timeout_s, --timeout). A wrong reply
      command, no reply, a reply with a bad CRC, or the controller closing the connection
      first fail. No reply to a request documented without one is fine. Not checked: the capture
      ends (or the client closes) within the timeout, or the request broke its schema or is not
      JSON (no reply is owed to it; one that comes is its own, and a valid request of the same
      command after it is paired as if it had not been sent). The heartbeat is HEARTBEAT-ECHO's.
    params: {exclude: [0x7266]}

  - id: PAIR-ECHO
    kind: echo
    severity: error
    side: controller
    section: behavior.md/Identity and ranges
    messages: all
    description: >
      A reply carries back the request's robot and conveyorID where it has them (0x4813 and
      0x4819 may omit them), and the point number or limit type it answers for.
    params:
      exclude: [0x7266]
      fields: [robot, conveyorID]
      also: {0x4812: [posNum], 0x4814: [posNum], 0x4833: [type]}

  - id: PAIR-UNSOLICITED
    kind: unsolicited
    severity: warning
    side: controller
    section: wire-format.md/Replies and errors
    messages: all
    description: >
      The controller sends replies only while a request they answer is pending (pushes
      0x2B03/0x2B04 excepted); an invalid request's reply is its own, not unsolicited. A reply matching no request right after a gap in the client's
      stream is not checked (its request may be in the lost bytes).

  - id: HEARTBEAT-ECHO
    kind: heartbeat-echo
    severity: error
    side: controller
    section: wire-format.md/Heartbeat
    messages: [0x7266, 0x7267]
    description: >
      Every 0x7266 is answered by 0x7267 within the reply timeout, carrying the same time.
    params: {request: 0x7266, reply: 0x7267, field: time}

  # -- workflows --------------------------------------------------------------------------------
  - id: WF-CALC-3POINTS
    kind: calc-three-points
    severity: error
    side: controller
    section: 传送带坐标系标定/计算用户坐标系 (behavior.md/Workflows 1)
    messages: [0x4810, 0x3C02, 0x4811, 0x4814, 0x4815, 0x4835, 0x4836]
    description: >
      0x4810's 0x3C02 reports result true only when posNum 1, 2 and 3 were recorded (0x4811)
      since the last clear (0x4814 of that point) or cancel (0x4815, read as discarding every
      point: behavior.md's inference). Where the reply carries status, O, X and Y say whether
      points 1, 2 and 3 are recorded. Fails when the capture shows a point cleared or cancelled
      and not recorded again before a result true (or a status flag contradicting a known
      point). Not checked: result true while some point's history is not in the capture (no
      0x4811, 0x4814 or 0x4815 for it). A result false is always allowed (three points may still
      not define a frame). A parameter copy onto the conveyor or its clear makes its points
      unknown.
    params:
      workflow: calibration   # profile.yaml: the commands, the point field and the status flags
      forget_on: {0x4835: dstConveyorID, 0x4836: conveyorID}

  - id: WF-MOVE-AFTER-INQUIRE
    kind: requires-prior
    severity: error
    side: client
    section: 传送带跟踪位置参数/运动到指定的位置 (注:先0x4831再0x4837)
    messages: [0x4837, 0x4831]
    description: >
      The client sends 0x4837 only after a 0x4831 for the same robot and conveyor. Passes when a
      0x4831 was seen earlier in the capture, on any connection; fails when none was and the
      capture holds the 0x4837's whole connection (its opening seen, no gap); otherwise not
      checked (the 0x4831 may precede the capture). A failure is the client's fault.
    params: {workflow: move_after_inquire}

  - id: WF-POSITION-PERSIST
    kind: persist-after-write
    severity: error
    side: controller
    section: 传送带跟踪位置参数/标定位置 (注:需要用0x4830写入保持)
    messages: [0x4833, 0x4834, 0x4830, 0x4831, 0x4832, 0x4835, 0x4836]
    description: >
      A 0x4833 teaching shows in 0x4832's position.posToMove only after a 0x4830. (a) A 0x4832
      after a 0x4833 of type t with no 0x4830 since must show posToMove[t-1] unchanged from the
      previous 0x4832 (not checked when the capture holds no previous 0x4832). (b) The first
      0x4832 after a 0x4830 must show, for each type t taught before it, 0x4834's value at
      posToMove[t-1][axis] (x for types 1, 2, 7; y for 3, 4; z for 5, 6); not checked when the
      0x4834 value is not in the capture. A copy onto the conveyor or its clear forgets what was
      taught.
    params:
      workflow: teach         # profile.yaml: 0x4833/0x4834, the range group (set 0x4830, poses at its `taught`), axes
      tolerance: 0.001
      forget_on: {0x4835: dstConveyorID, 0x4836: conveyorID}

  - id: WF-SENSOR-IDENT
    kind: requires-setting
    severity: warning
    side: client
    section: 传感器位置标定 (behavior.md/Workflows 2)
    messages: [0x4818, 0x481A, 0x481E, 0x4822, 0x4823, 0x4804, 0x4805, 0x4806, 0x4835, 0x4836]
    description: >
      Sensor position calibration (0x4818, 0x481A, 0x481E, 0x4822, 0x4823) applies only when
      workpieces are identified by a sensor: identification.type 1, as last stored by 0x4804 or
      read by 0x4805/0x4806 in the capture. Fails when the known type is another; not checked
      while it is unknown (not in the capture, or forgotten by a copy onto the conveyor or its
      clear). A failure is the client's doing.
    params:
      workflow: sensor_calibration   # profile.yaml: the steps, and identification.type 1 (set 0x4804, read 0x4805/0x4806)
      forget_on: {0x4835: dstConveyorID, 0x4836: conveyorID}

  # -- state consistency ------------------------------------------------------------------------
  - id: STATE-SET-INQUIRE
    kind: set-inquire
    severity: error
    side: controller
    section: behavior.md/Workflows 4 (set then inquire)
    messages: [0x4801, 0x4802, 0x4803, 0x4804, 0x4805, 0x4806, 0x4823, 0x4816, 0x4817, 0x4822, 0x4820,
               0x4830, 0x4831, 0x4832, 0x483A, 0x483B, 0x483C, 0x483D, 0x4835, 0x4836]
    description: >
      What a set stored (0x4801, 0x4804, 0x4823, 0x4830, 0x483A), the next matching inquiry of the
      same robot and conveyor returns, on any connection of the capture (groups and masked live
      fields: parameters.groups); undocumented fields of the set are ignored. Numbers compare
      within parameters.tolerance; a reply may carry more than the set (extra fields, 0x483C's
      7th entry). Not checked: an inquiry whose group was never set in the capture, or was
      changed since by a request with unpredictable effect (changed_by), a malformed set, a set
      outside the domain of valid input (domain.yaml), a partial set (STATE-PARTIAL-SET's), or a
      gap in the client's stream.
  - id: STATE-PARTIAL-SET
    kind: set-inquire
    severity: warning
    side: controller
    section: behavior.md/Workflows 4 (set then inquire); the spec does not say a set must carry every field
    messages: [0x4801, 0x4802, 0x4803, 0x4804, 0x4805, 0x4806, 0x4823, 0x4816, 0x4817, 0x4822, 0x4820,
               0x4830, 0x4831, 0x4832, 0x483A, 0x483B, 0x483C, 0x483D, 0x4835, 0x4836]
    description: >
      After a partial set (documented fields left out, REQUEST-PARTIAL), the next matching
      inquiry returns the documented fields it carried (nested too: a 0x4801 carrying only
      conveyor.userCoord asserts just that). Whether a controller stores a partial set or
      ignores it is not documented, so a reply without the carried values is an observation.
      A partial set read back as carried counts as stored from then on (for STATE-SET-INQUIRE,
      STATE-COPY, STATE-CLEAR); one not read back makes a copy of the group not checked.
    params: {partial: true}
  - id: STATE-COPY
    kind: copy
    severity: error
    side: controller
    section: 传送带参数管理/复制传送带参数 (behavior.md/Workflows 5)
    messages: [0x4801, 0x4802, 0x4803, 0x4804, 0x4805, 0x4806, 0x4823, 0x4816, 0x4817, 0x4822, 0x4820,
               0x4830, 0x4831, 0x4832, 0x483A, 0x483B, 0x483C, 0x483D, 0x4835, 0x4836]
    description: >
      After 0x4835 copies srcConveyorID to dstConveyorID, the destination's next inquiry of each
      parameter group returns the source's values at the time of the copy (known from a set or
      an inquiry of the source in the capture). Not checked: the source's values were not known.
  - id: STATE-CLEAR
    kind: clear
    severity: warning
    side: controller
    section: 传送带参数管理/清空传送带参数 (behavior.md/Workflows 5)
    messages: [0x4801, 0x4802, 0x4803, 0x4804, 0x4805, 0x4806, 0x4823, 0x4816, 0x4817, 0x4822, 0x4820,
               0x4830, 0x4831, 0x4832, 0x483A, 0x483B, 0x483C, 0x483D, 0x4835, 0x4836]
    description: >
      After 0x4836, the next inquiry of each parameter group returns the defaults. They are not
      documented, and a set or a copy may store exactly them, so values coming back unchanged
      prove nothing by themselves: hence a warning, and this criterion. A conformant controller
      resets a group to the same defaults after every clear, on every conveyor; the first
      clear's inquiry of a group in the capture shows them, and every later clear's inquiry must
      return the same (values held before it that differ from them must not come back
      unchanged). Not checked: the first clear of a group in the capture, unless it visibly
      changed the values (a pass). A malformed clear or copy makes the conveyor's values unknown
      (the controller may have ignored it).
  - id: STATE-DEG-RAD
    kind: deg-rad-twins
    severity: error
    side: controller
    section: behavior.md/Identity and ranges (angles; 弧度制 and 角度制 fields)
    messages: [0x480F, 0x4817, 0x481D, 0x483C, 0x483E]
    description: >
      A field without Deg is in radians and its ...Deg twin is the same quantity in degrees:
      angles agree by either standard conversion (x*180/pi or math.degrees) within rel of their
      magnitude, or, below 1e15 degrees, within angle_deg modulo 360; a degree twin that is
      infinite because the conversion overflows agrees. Lengths (x, y, z) are equal within
      max(linear, rel * magnitude). Entries beyond the documented six (0x483C's 7th) are not
      compared.
    params:
      angle_deg: 0.01
      linear: 0.001
      rel: 1.0e-6
      twins:
        0x480F: [{rad: userFrame, deg: userFrameDeg, linear: [0, 1, 2], angular: [3, 4, 5]}]
        0x4817: [{rad: sensorPos, deg: sensorPosDeg, linear: [X, Y, Z], angular: [A, B, C]}]
        0x481D: [{rad: grabGesture, deg: grabGestureDeg, linear: [Z], angular: [A, B, C]}]
        0x483C: [{rad: pos, deg: posDeg, linear: [0, 1, 2], angular: [3, 4, 5]}]
        0x483E: [{rad: pos, deg: posDeg, linear: [0, 1, 2], angular: [3, 4, 5]}]
