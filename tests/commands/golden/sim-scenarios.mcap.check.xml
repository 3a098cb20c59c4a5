<?xml version="1.0" encoding="utf-8"?>
<testsuites name="proto-probe check rtl-22.07" tests="24" failures="0" errors="0">
  <testsuite name="proto-probe check rtl-22.07" tests="24" failures="0" errors="0" skipped="3">
    <properties>
      <property name="target" value="captures/sim-scenarios.mcap" />
      <property name="profile" value="rtl-22.07" />
      <property name="verdict" value="pass" />
      <property name="strict" value="false" />
      <property name="judge" value="both" />
      <property name="sides.controller" value="pass" />
      <property name="sides.client" value="pass" />
    </properties>
    <testcase classname="proto-probe.rtl-22.07" name="CONN-CLOSED-ON-MALFORMED">
      <properties>
        <property name="side" value="controller" />
      </properties>
      <skipped message="not exercised by the session" />
      <system-out>checked 0, failed 0, not checked 0
warning: wire-format.md/Replies and errors (reaction to a bad frame not documented)
After a malformed frame from the client (any decode error), the controller keeps the connection open: a close by the controller within window_s of it, before the client ended its side, is reported. The reaction is undocumented, so this is an observation.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="FRAME-CRC">
      <properties>
        <property name="side" value="sender" />
      </properties>
      <system-out>checked 427, failed 0, not checked 0
error: wire-format.md/Frame (crc)
Every frame's CRC-32 over length, command and payload matches. A reply arriving with a bad CRC also fails PAIR-REPLY for its request.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="FRAME-JSON">
      <properties>
        <property name="side" value="sender" />
      </properties>
      <system-out>checked 427, failed 0, not checked 0
error: wire-format.md/Frame (payload)
Every non-empty payload is UTF-8 JSON text (strict JSON, no NaN or Infinity).</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="FRAME-LENGTH">
      <properties>
        <property name="side" value="sender" />
      </properties>
      <system-out>checked 427, failed 0, not checked 0
error: wire-format.md/Frame (length)
A frame's length is within the profile's limit (65535) and the stream holds the whole frame. A frame cut off by the end of its stream fails once the stream is known to have ended (a close); cut off by the end of the capture, it is not checked.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="FRAME-SYNC">
      <properties>
        <property name="side" value="sender" />
      </properties>
      <system-out>checked 427, failed 0, not checked 0
error: wire-format.md/Frame (sync 4E 66)
Every byte of both streams belongs to a frame starting with the sync bytes 4E 66; bytes skipped while hunting for sync are reported. Bytes before the first whole frame of a stream the capture joined mid-way (after a gap, or a connection whose opening is not in the capture) are not checked.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="HEARTBEAT-ECHO">
      <properties>
        <property name="side" value="controller" />
      </properties>
      <system-out>checked 5, failed 0, not checked 0
error: wire-format.md/Heartbeat
Every 0x7266 is answered by 0x7267 within the reply timeout, carrying the same time.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="PAIR-ECHO">
      <properties>
        <property name="side" value="controller" />
      </properties>
      <system-out>checked 152, failed 0, not checked 0
error: behavior.md/Identity and ranges
A reply carries back the request's robot and conveyorID where it has them (0x4813 and 0x4819 may omit them), and the point number or limit type it answers for.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="PAIR-REPLY">
      <properties>
        <property name="side" value="controller" />
      </properties>
      <system-out>checked 165, failed 0, not checked 0
error: behavior.md/Request -&gt; reply
Every request the profile says is answered gets exactly its paired reply command (0x4820 by its type) within the reply timeout (profile reply_timeout_s, --timeout). A wrong reply command, no reply, a reply with a bad CRC, or the controller closing the connection first fail. No reply to a request documented without one is fine. Not checked: the capture ends (or the client closes) within the timeout, or the request broke its schema or is not JSON (no reply is owed to it; one that comes is its own, and a valid request of the same command after it is paired as if it had not been sent). The heartbeat is HEARTBEAT-ECHO's.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="PAIR-UNSOLICITED">
      <properties>
        <property name="side" value="controller" />
      </properties>
      <system-out>checked 170, failed 0, not checked 0
warning: wire-format.md/Replies and errors
The controller sends replies only while a request they answer is pending (pushes 0x2B03/0x2B04 excepted); an invalid request's reply is its own, not unsolicited. A reply matching no request right after a gap in the client's stream is not checked (its request may be in the lost bytes).</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="REPLY-EXTRA-FIELD">
      <properties>
        <property name="side" value="controller" />
      </properties>
      <system-out>checked 170, failed 0, not checked 0
warning: every reply's spec section (schemas/rtl-22.07/0xNNNN.json)
Replies carry only documented fields. One finding per command word and set of undocumented fields; every such reply counts as failed in the coverage.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="REPLY-SCHEMA">
      <properties>
        <property name="side" value="controller" />
      </properties>
      <system-out>checked 170, failed 0, not checked 0
error: every reply's spec section (schemas/rtl-22.07/0xNNNN.json)
Every reply and push from the controller matches its schema (open: extra fields allowed).</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="REQUEST-PARTIAL">
      <properties>
        <property name="side" value="client" />
      </properties>
      <system-out>checked 257, failed 0, not checked 0
warning: every request's spec section (schemas/rtl-22.07/0xNNNN.json; the spec's examples carry every field)
Every request that matches its schema carries every documented field (a set of only some of them is a partial set). The spec shows full examples but does not say a set must carry every field, and the vendor's own HMI saves partial sets, so this is a client deviation. Conditional fields count only with their condition (0x4804 detectSrc: visionID for type 0, DI_capturePos for 1, globalVar for 2). The STATE-* rules compare what a partial set carried. One finding per command word and set of fields left out; every such request counts as failed in the coverage.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="REQUEST-SCHEMA">
      <properties>
        <property name="side" value="client" />
      </properties>
      <system-out>checked 257, failed 0, not checked 0
error: every request's spec section (schemas/rtl-22.07/0xNNNN.json)
Every request the client sent matches what its schema makes it get right: the types, ranges and enums of the fields it carries, and its identity fields (robot, the conveyor ids, and what the request is about: 0x4811/0x4812/0x4814 posNum, 0x4820/0x4833/0x4837 type, 0x7266 time; profile.yaml identity_fields). Documented fields left out and undocumented fields added are REQUEST-PARTIAL's and REQUEST-UNDOCUMENTED-FIELD's. A failure is the client's fault.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="REQUEST-UNDOCUMENTED-FIELD">
      <properties>
        <property name="side" value="client" />
      </properties>
      <system-out>checked 257, failed 0, not checked 0
warning: every request's spec section (schemas/rtl-22.07/0xNNNN.json)
Every request that matches its schema carries only documented fields. The controller's reaction to an unknown field is undocumented (ignoring it is the likely one), so this is a client deviation; the STATE-* rules ignore undocumented fields. One finding per command word and set of undocumented fields; every such request counts as failed in the coverage.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="REQUEST-UNKNOWN">
      <properties>
        <property name="side" value="client" />
      </properties>
      <system-out>checked 257, failed 0, not checked 0
warning: conveyor-tracking-protocol.txt (the command words of the profile)
The client sends only the profile's requests: no unknown command words, no reply or push command words. A failure is the client's fault.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="STATE-CLEAR">
      <properties>
        <property name="side" value="controller" />
      </properties>
      <system-out>checked 90, failed 0, not checked 5
warning: 传送带参数管理/清空传送带参数 (behavior.md/Workflows 5)
After 0x4836, the next inquiry of each parameter group returns the defaults. They are not documented, and a set or a copy may store exactly them, so values coming back unchanged prove nothing by themselves: hence a warning, and this criterion. A conformant controller resets a group to the same defaults after every clear, on every conveyor; the first clear's inquiry of a group in the capture shows them, and every later clear's inquiry must return the same (values held before it that differ from them must not come back unchanged). Not checked: the first clear of a group in the capture, unless it visibly changed the values (a pass). A malformed clear or copy makes the conveyor's values unknown (the controller may have ignored it).</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="STATE-COPY">
      <properties>
        <property name="side" value="controller" />
      </properties>
      <system-out>checked 5, failed 0, not checked 0
error: 传送带参数管理/复制传送带参数 (behavior.md/Workflows 5)
After 0x4835 copies srcConveyorID to dstConveyorID, the destination's next inquiry of each parameter group returns the source's values at the time of the copy (known from a set or an inquiry of the source in the capture). Not checked: the source's values were not known.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="STATE-DEG-RAD">
      <properties>
        <property name="side" value="controller" />
      </properties>
      <system-out>checked 60, failed 0, not checked 0
error: behavior.md/Identity and ranges (angles; 弧度制 and 角度制 fields)
A field without Deg is in radians and its ...Deg twin is the same quantity in degrees: angles agree by either standard conversion (x*180/pi or math.degrees) within rel of their magnitude, or, below 1e15 degrees, within angle_deg modulo 360; a degree twin that is infinite because the conversion overflows agrees. Lengths (x, y, z) are equal within max(linear, rel * magnitude). Entries beyond the documented six (0x483C's 7th) are not compared.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="STATE-PARTIAL-SET">
      <properties>
        <property name="side" value="controller" />
      </properties>
      <skipped message="not exercised by the session" />
      <system-out>checked 0, failed 0, not checked 0
warning: behavior.md/Workflows 4 (set then inquire); the spec does not say a set must carry every field
After a partial set (documented fields left out, REQUEST-PARTIAL), the next matching inquiry returns the documented fields it carried (nested too: a 0x4801 carrying only conveyor.userCoord asserts just that). Whether a controller stores a partial set or ignores it is not documented, so a reply without the carried values is an observation. A partial set read back as carried counts as stored from then on (for STATE-SET-INQUIRE, STATE-COPY, STATE-CLEAR); one not read back makes a copy of the group not checked.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="STATE-SET-INQUIRE">
      <properties>
        <property name="side" value="controller" />
      </properties>
      <system-out>checked 13, failed 0, not checked 12
error: behavior.md/Workflows 4 (set then inquire)
What a set stored (0x4801, 0x4804, 0x4823, 0x4830, 0x483A), the next matching inquiry of the same robot and conveyor returns, on any connection of the capture (groups and masked live fields: parameters.groups); undocumented fields of the set are ignored. Numbers compare within parameters.tolerance; a reply may carry more than the set (extra fields, 0x483C's 7th entry). Not checked: an inquiry whose group was never set in the capture, or was changed since by a request with unpredictable effect (changed_by), a malformed set, a set outside the domain of valid input (domain.yaml), a partial set (STATE-PARTIAL-SET's), or a gap in the client's stream.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="WF-CALC-3POINTS">
      <properties>
        <property name="side" value="controller" />
      </properties>
      <system-out>checked 6, failed 0, not checked 0
error: 传送带坐标系标定/计算用户坐标系 (behavior.md/Workflows 1)
0x4810's 0x3C02 reports result true only when posNum 1, 2 and 3 were recorded (0x4811) since the last clear (0x4814 of that point) or cancel (0x4815, read as discarding every point: behavior.md's inference). Where the reply carries status, O, X and Y say whether points 1, 2 and 3 are recorded. Fails when the capture shows a point cleared or cancelled and not recorded again before a result true (or a status flag contradicting a known point). Not checked: result true while some point's history is not in the capture (no 0x4811, 0x4814 or 0x4815 for it). A result false is always allowed (three points may still not define a frame). A parameter copy onto the conveyor or its clear makes its points unknown.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="WF-MOVE-AFTER-INQUIRE">
      <properties>
        <property name="side" value="client" />
      </properties>
      <skipped message="not exercised by the session" />
      <system-out>checked 0, failed 0, not checked 0
error: 传送带跟踪位置参数/运动到指定的位置 (注:先0x4831再0x4837)
The client sends 0x4837 only after a 0x4831 for the same robot and conveyor. Passes when a 0x4831 was seen earlier in the capture, on any connection; fails when none was and the capture holds the 0x4837's whole connection (its opening seen, no gap); otherwise not checked (the 0x4831 may precede the capture). A failure is the client's fault.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="WF-POSITION-PERSIST">
      <properties>
        <property name="side" value="controller" />
      </properties>
      <system-out>checked 16, failed 0, not checked 0
error: 传送带跟踪位置参数/标定位置 (注:需要用0x4830写入保持)
A 0x4833 teaching shows in 0x4832's position.posToMove only after a 0x4830. (a) A 0x4832 after a 0x4833 of type t with no 0x4830 since must show posToMove[t-1] unchanged from the previous 0x4832 (not checked when the capture holds no previous 0x4832). (b) The first 0x4832 after a 0x4830 must show, for each type t taught before it, 0x4834's value at posToMove[t-1][axis] (x for types 1, 2, 7; y for 3, 4; z for 5, 6); not checked when the 0x4834 value is not in the capture. A copy onto the conveyor or its clear forgets what was taught.</system-out>
    </testcase>
    <testcase classname="proto-probe.rtl-22.07" name="WF-SENSOR-IDENT">
      <properties>
        <property name="side" value="client" />
      </properties>
      <system-out>checked 12, failed 0, not checked 0
warning: 传感器位置标定 (behavior.md/Workflows 2)
Sensor position calibration (0x4818, 0x481A, 0x481E, 0x4822, 0x4823) applies only when workpieces are identified by a sensor: identification.type 1, as last stored by 0x4804 or read by 0x4805/0x4806 in the capture. Fails when the known type is another; not checked while it is unknown (not in the capture, or forgotten by a copy onto the conveyor or its clear). A failure is the client's doing.</system-out>
    </testcase>
  </testsuite>
</testsuites>
