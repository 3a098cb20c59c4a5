# Certification plan for firmware profile rtl-22.07: what `proto-probe certify` checks on top of
# the shared rules (rules.yaml), the expected-state model of the controller, the named scenarios run
# before exploration, and what the robustness phase sends.  Sources: ../../../shared/spec/behavior.md
# (restated from spec/conveyor-tracking-protocol.txt) and the wire-format notes.
#
# Placeholders in payload templates: {robot}, {conveyor} (the first --conveyor), {conveyor2} (the
# second), {idle} (the keep-alive idle period).  A step's payload starts from the command's ids
# ({robot} and {conveyor}, or {conveyor2} with `on: conveyor2`); `example: true` starts from the
# schema's first example instead (its ids replaced); `payload` is merged over that start.

rules:
  # `side` (required, as in rules.yaml): whose behaviour a rule judges; certify's own checks all
  # judge the controller.  The model's checks: `same_as` names the shared rule that reports the same
  # defect, so that a defect both catch is reported once (the shared rule's finding, with ours merged
  # as evidence)
  - {id: MODEL-SET-INQUIRE, severity: error, side: controller, section: behavior/workflows-4, same_as: STATE-SET-INQUIRE,
     description: "what 0x4801/0x4804/0x4823/0x4830/0x483A stored, the matching inquiry returns (live fields masked)"}
  - {id: MODEL-COPY, severity: error, side: controller, section: behavior/workflows-5, same_as: STATE-COPY,
     description: "after 0x4835 the destination conveyor's parameters equal the source's"}
  - {id: MODEL-CLEAR, severity: error, side: controller, section: behavior/workflows-5, same_as: STATE-CLEAR,
     description: "after 0x4836 the conveyor's parameters are back to the defaults it showed after the first clear"}
  - {id: MODEL-CALC, severity: error, side: controller, section: behavior/workflows-1, same_as: WF-CALC-3POINTS,
     description: "0x3C02 result is true exactly when points 1, 2 and 3 are recorded; status O/X/Y says which are"}
  - {id: MODEL-TEACH, severity: error, side: controller, section: behavior/workflows-3, same_as: WF-POSITION-PERSIST,
     description: "0x4833 changes nothing 0x4831 returns until 0x4830; then posToMove[type-1] holds the taught coordinate"}
  - {id: MODEL-STABLE, severity: warning, side: controller, section: behavior/request-reply,
     description: "stored data read twice with nothing in between that changes it reads the same (inferred)"}
  - {id: MODEL-REPLY, severity: error, side: controller, section: wire-format/replies-and-errors, same_as: PAIR-REPLY,
     description: "a request with a documented reply gets that reply, as a valid frame, within the timeout"}
  - {id: MODEL-HEARTBEAT, severity: error, side: controller, section: wire-format/heartbeat, same_as: HEARTBEAT-ECHO,
     description: "every heartbeat is answered by 0x7267 with the same time, and keeps an idle connection open"}
  - {id: SCENARIO-EXPECT, severity: error, side: controller, section: behavior/workflows,
     description: "a step of a named scenario gets the answer the spec documents for it"}
  # the robustness phase's checks: what a controller does with malformed or invalid input is not
  # documented (behavior.md: observe and report, never assume), hence warnings (errors with --strict)
  - {id: ROBUST-DISCONNECT, severity: warning, side: controller, section: wire-format/receiving, same_as: CONN-CLOSED-ON-MALFORMED,
     description: "the controller keeps the connection open after malformed or invalid input"}
  - {id: ROBUST-UNRESPONSIVE, severity: warning, side: controller, section: wire-format/receiving,
     description: "the controller still answers requests after malformed or invalid input"}
  - {id: ROBUST-STATE, severity: warning, side: controller, section: wire-format/replies-and-errors,
     description: "malformed or invalid input changes none of the controller's stored state"}
  - {id: ROBUST-RESYNC, severity: warning, side: controller, section: wire-format/receiving,
     description: "the valid request right after malformed bytes is not lost (the receiver resynchronises)"}
  - {id: ROBUST-ACCEPTED, severity: warning, side: controller, section: wire-format/replies-and-errors,
     description: "a frame with a bad CRC or a request breaking its schema is not answered as if it were valid"}

# Before every scenario and every exploration example, on every touched conveyor: a known state
# (cleared parameters, no calibration in progress), read back so that every unit of work shows
# the defaults it starts from and a reproduction file needs nothing before it.
reset:
  - {send: 0x4836}
  - {send: 0x4815}
  - {send: 0x4821}
  - {send: 0x4802}
  - {send: 0x4805}
  - {send: 0x4816}
  - {send: 0x4831}
  - {send: 0x483B}

model:
  # The stored state the model tracks per (robot, conveyor) is the profile's parameter groups
  # (profile.yaml `parameters`: which inquiry returns each group, which set command writes it,
  # its fields and masked live fields, what 0x4835 copies and 0x4836 resets, the requests that
  # change it otherwise, and the tolerance of stored numbers), the groups check's STATE-* rules
  # follow; beyond them, it follows the workflows of profile.yaml (`workflows`: calibration,
  # teach), which check's workflow rules read too.  0x4810's 0x3C02 result is expected false
  # unless every point is recorded, and true when they are and span a plane (their x, y as their
  # read-back gives them are not on one line: a robot that did not move between the points
  # gives no frame); a taught coordinate reaches the group's taught poses once its set persists it.
  {}

# Exploration: which requests a workflow allows when (behavior.md "Workflows the spec names").
workflow:
  # sensor calibration's steps (profile.yaml `workflows.sensor_calibration`) are sent only under
  # sensor identification; so is this one of the spec's sensor calibration section, which clears
  # the calibration: certify's choice, not a rule (the spec does not say a controller refuses it)
  also_under_sensor: [0x4820]
  # 0x4837 is sent right after a 0x4831 of the same conveyor (profile.yaml `workflows.move_after_inquire`)

scenarios:
  - id: sweep
    title: every request once, in catalog order
    steps:
      - {send: 0x4801, example: true}
      - {send: 0x4802}
      - {send: 0x4804, example: true, payload: {identification: {type: 1, sensorTrg: 1}}}
      - {send: 0x4805}
      - {send: 0x4807}
      - {send: 0x480E}
      - {send: 0x4811, payload: {posNum: 1}}
      - {send: 0x4810, expect: {reply: 0x3C02, payload: {result: false}}}
      - {send: 0x4812, payload: {posNum: 1}}
      - {send: 0x4814, payload: {posNum: 1}}
      - {send: 0x4815}
      - {send: 0x4816}
      - {send: 0x4818}
      - {send: 0x481A}
      - {send: 0x481C}
      - {send: 0x481E}
      - {send: 0x4820, payload: {type: 0}}
      - {send: 0x4820, payload: {type: 1}}
      - {send: 0x4821}
      - {send: 0x4822}
      - {send: 0x4823, example: true}
      - {send: 0x4816}
      - {send: 0x4830, example: true}
      - {send: 0x4831}
      - {send: 0x4833, payload: {type: 1}}
      - {send: 0x4837, payload: {type: 1}}
      - {send: 0x483A, example: true}
      - {send: 0x483B}
      - {send: 0x483D}
      - {send: 0x483F}
      # copy once every group holds set values (a copy of defaults would prove nothing)
      - {send: 0x4835, payload: {srcConveyorID: "{conveyor}", dstConveyorID: "{conveyor2}"}}
      - {send: 0x4836}
      - {send: 0x7266, payload: {time: 1765600000000}, expect: {reply: 0x7267, payload: {time: 1765600000000}}}

  - id: user-frame-calibration
    title: three-point user-frame calibration
    steps:
      - {send: 0x4811, payload: {posNum: 1}}
      - {send: 0x4812, payload: {posNum: 1}}
      - {send: 0x4811, payload: {posNum: 2}}
      - {send: 0x4810, expect: {reply: 0x3C02, payload: {result: false}}}
      - {send: 0x4811, payload: {posNum: 3}}
      - {send: 0x4812, payload: {posNum: 2}}
      - {send: 0x4812, payload: {posNum: 3}}
      - {send: 0x4810, expect: {reply: 0x3C02, payload: {result: true}}}
      - {send: 0x480E}

  - id: calibration-clear-cancel
    title: clear one point, record it again, cancel
    steps:
      - {send: 0x4811, payload: {posNum: 3}}
      - {send: 0x4811, payload: {posNum: 1}}
      - {send: 0x4811, payload: {posNum: 2}}
      - {send: 0x4814, payload: {posNum: 2}}
      - {send: 0x4810, expect: {reply: 0x3C02, payload: {result: false}}}
      - {send: 0x4811, payload: {posNum: 2}}
      - {send: 0x4810, expect: {reply: 0x3C02, payload: {result: true}}}
      - {send: 0x4815}
      # behavior.md: cancel discarding every point is inferred, hence a warning
      - {send: 0x4810, expect: {reply: 0x3C02, payload: {result: false}, severity: warning}}

  - id: sensor-calibration
    title: sensor position calibration with sensor identification
    steps:
      - {send: 0x4804, example: true, payload: {identification: {type: 1, sensorTrg: 1}}}
      - {send: 0x4805}
      - {send: 0x4818}
      - {send: 0x481A}
      - {send: 0x4818}
      - {send: 0x481E}
      - {send: 0x481C}
      - {send: 0x4822}
      - {send: 0x4816}
      - {send: 0x4823, example: true}
      - {send: 0x4816}
      - {send: 0x4820, payload: {type: 0}}
      - {send: 0x4820, payload: {type: 1}}
      - {send: 0x4821}

  - id: range-teaching-persist
    title: teach every tracking limit, then persist with 0x4830
    steps:
      - {send: 0x4831}
      - {send: 0x4833, payload: {type: 1}}
      - {send: 0x4833, payload: {type: 2}}
      - {send: 0x4833, payload: {type: 3}}
      - {send: 0x4833, payload: {type: 4}}
      - {send: 0x4833, payload: {type: 5}}
      - {send: 0x4833, payload: {type: 6}}
      - {send: 0x4833, payload: {type: 7}}
      - {send: 0x4831}
      - {send: 0x4830, example: true}
      - {send: 0x4831}

  - id: range-teaching-no-persist
    title: taught limits change nothing until 0x4830
    steps:
      - {send: 0x4830, example: true}
      - {send: 0x4831}
      - {send: 0x4833, payload: {type: 3}}
      - {send: 0x4833, payload: {type: 5}}
      - {send: 0x4831}

  - id: move-to-taught
    title: move to a taught pose and to the wait point (needs --allow-motion)
    motion: true
    steps:
      - {send: 0x4833, payload: {type: 1}}
      - {send: 0x4830, example: true}
      - {send: 0x4831}
      - {send: 0x4837, payload: {type: 1}}
      - {send: 0x483D}
      - {send: 0x483F}
      - {send: 0x483B}

  - id: copy-clear
    title: copy every parameter to the second conveyor, then clear it
    conveyors: 2
    steps:
      - {send: 0x4802, at: conveyor2}
      - {send: 0x4805, at: conveyor2}
      - {send: 0x4816, at: conveyor2}
      - {send: 0x4831, at: conveyor2}
      - {send: 0x483B, at: conveyor2}
      - {send: 0x4801, example: true}
      - {send: 0x4804, example: true, payload: {identification: {type: 1, sensorTrg: 1}}}
      - {send: 0x4823, example: true}
      - {send: 0x4830, example: true}
      - {send: 0x483A, example: true}
      - {send: 0x4835, payload: {srcConveyorID: "{conveyor}", dstConveyorID: "{conveyor2}"}}
      - {send: 0x4802, at: conveyor2}
      - {send: 0x4805, at: conveyor2}
      - {send: 0x4816, at: conveyor2}
      - {send: 0x4831, at: conveyor2}
      - {send: 0x483B, at: conveyor2}
      - {send: 0x4836, at: conveyor2}
      - {send: 0x4802, at: conveyor2}
      - {send: 0x4805, at: conveyor2}
      - {send: 0x4816, at: conveyor2}
      - {send: 0x4831, at: conveyor2}
      - {send: 0x483B, at: conveyor2}
      - {send: 0x4802}
      - {send: 0x483B}

  - id: wait-point
    title: set, read back and calibrate the wait point
    steps:
      - {send: 0x483A, example: true}
      - {send: 0x483B}
      - {send: 0x483D}
      - {send: 0x483B}

  - id: heartbeat-keepalive
    title: heartbeat keeps the connection open across an idle period longer than the controller's timeout
    steps:
      - {send: 0x4802}
      - {idle: "{idle}"}
      - {send: 0x4802, expect: {reply: 0x4803}}

robustness:
  # sent after every case: its answer shows the controller still listens; the first whose reply is
  # not one the case itself might get is used
  probes:
    - {send: 0x4812, payload: {posNum: 1}}
    - {send: 0x4802}
  # malformed frames, each built from a valid read-only request (never a command that changes or moves anything)
  framing:
    - {case: bad-crc, send: 0x4812, payload: {posNum: 2}}
    - {case: garbage, length: 48}
    - {case: truncated, send: 0x4812, payload: {posNum: 2}, cut: 10}
    - {case: unknown-command, command: 0x48FF}
    - {case: unknown-command, command: 0x4800}
    - {case: invalid-json, send: 0x4812, text: '{"robot":{robot},"conveyorID":{conveyor},"posNum":2'}
    - {case: invalid-json, send: 0x4812, text: '{robot:{robot},conveyorID:{conveyor},posNum:2}'}
    - {case: not-utf8, send: 0x4812, hex: 7bfffe7d}
    - {case: empty-payload, send: 0x4812}
  # requests breaking exactly one location of their schema (wrong type, out of range, not in the
  # enum, a required field left out, an undocumented field, too few or too many items); the robot
  # and conveyor ids are never broken; robot-moving commands are never sent here.  out_of_domain:
  # requests the schema allows with one value outside the domain of valid input (domain.yaml: an
  # encoder limit beyond 2**53, an angle without a finite degree twin, a minimum above its
  # maximum); what the controller does with them is undocumented (it may store, clamp or ignore
  # them), so the model forgets the group they set and only the ROBUST-* warnings apply
  values: {per_command: 2, max_cases: 48, out_of_domain: 2}
  # shared rules that still judge the exchanges of a robustness case (others are about our own
  # deliberately broken frames and are listed in the case's log instead of reported)
  shared_rules_kept: [CONN-CLOSED-ON-MALFORMED]
  # read-only requests: the only ones ever sent with a payload that is not a JSON object naming the ids
  read_only: [0x4802, 0x4805, 0x4807, 0x480E, 0x4812, 0x4816, 0x4818, 0x481C, 0x4831, 0x483B]
