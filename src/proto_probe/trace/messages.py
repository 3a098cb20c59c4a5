"""Frame -> Message: the payload parsed once and validated once, for every consumer of a record.

A `Message` is what the rules and the session pairing look at: the record it came from, the
command's entry in the profile, the parsed payload, its schema issues (errors) and, for a
request, its deviations from the documented shape (a partial set, an undocumented field:
warnings; such a request is still valid).  Payloads repeat (an idle belt answers the same
0x4808 thousands of times), so a message's parse and schema verdict are cached by its command and
payload bytes (parse results by the bytes alone).  Cached payloads are shared between messages:
consumers never mutate them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any, Final

import orjson

from ..protocol.catalog import MessageSpec, Profile, SchemaIssue, hexword
from ..protocol.numeric import as_int
from ..protocol.validation import VALID, Deviation, SchemaChecker, Verdict, without_undocumented
from ..wire.frame import Fill, Frame, PayloadError, PayloadNotJson, parse_payload
from .records import Direction, Record

#: bounded caches: a recording of unique payloads must not grow memory without limit
CACHE_LIMIT: Final = 65536
#: an issue's text is cut here in messages (jsonschema quotes the offending value whole); a
#: `Message` keeps it whole (a finding's details)
ISSUE_TEXT_LIMIT: Final = 300
TOO_DEEP: Final = SchemaIssue("", "payload nested too deeply to validate")


def shorten(issue: SchemaIssue) -> SchemaIssue:
    if len(issue.message) <= ISSUE_TEXT_LIMIT:
        return issue
    return SchemaIssue(issue.path, issue.message[:ISSUE_TEXT_LIMIT] + "...")


@dataclass(frozen=True, slots=True)
class Message:
    """One frame of the session as the rules see it."""

    record: Record
    command: int
    spec: MessageSpec | None  #: None for a command word the profile does not know
    payload: Any  #: the parsed JSON (None for an empty or unparsable payload)
    issues: tuple[SchemaIssue, ...] = ()  #: schema violations; () when valid or not validated
    error: PayloadError | None = None  #: set when the payload is not UTF-8 JSON
    #: a request's documented fields left out and undocumented ones added (not issues)
    deviations: tuple[Deviation, ...] = ()

    @property
    def seq(self) -> int:
        return self.record.seq

    @property
    def t(self) -> float:
        return self.record.t

    @property
    def conn(self) -> int:
        return self.record.conn

    @property
    def dir(self) -> Direction | None:
        return self.record.dir

    @property
    def hex(self) -> str:
        return hexword(self.command)

    @property
    def valid(self) -> bool:
        """A known command whose payload parsed and has no schema issue (deviations allowed)."""
        return self.spec is not None and self.error is None and not self.issues

    @property
    def partial(self) -> bool:
        """A request that leaves documented fields out (a partial set)."""
        return any(d.kind == "missing" for d in self.deviations)

    @property
    def documented(self) -> Any:
        """The payload without the undocumented fields a request carried (what a set stores)."""
        if not self.deviations:
            return self.payload
        return without_undocumented(self.payload, self.deviations)

    def get(self, name: str) -> Any:
        payload = self.payload
        return payload.get(name) if isinstance(payload, dict) else None

    @property
    def key(self) -> tuple[int, int] | None:
        """(robot, conveyorID) when the payload carries both as integers."""
        return identity(self.payload)


_new_object = object.__new__
_SET_RECORD, _SET_COMMAND, _SET_SPEC, _SET_PAYLOAD, _SET_ISSUES, _SET_ERROR, _SET_DEVIATIONS = (
    getattr(Message, name).__set__ for name in ("record", "command", "spec", "payload", "issues", "error", "deviations")
)


def new_message(
    record: Record,
    command: int,
    spec: MessageSpec | None,
    payload: Any,
    issues: tuple[SchemaIssue, ...],
    error: PayloadError | None,
    deviations: tuple[Deviation, ...],
) -> Message:
    """``Message(record, command, spec, payload, issues, error, deviations)`` without the frozen
    ``__init__``'s ``object.__setattr__`` calls (the reader makes one per frame)."""
    msg = _new_object(Message)
    _SET_RECORD(msg, record)
    _SET_COMMAND(msg, command)
    _SET_SPEC(msg, spec)
    _SET_PAYLOAD(msg, payload)
    _SET_ISSUES(msg, issues)
    _SET_ERROR(msg, error)
    _SET_DEVIATIONS(msg, deviations)
    return msg


def is_int(value: Any) -> bool:
    """Strictly an int (not a bool, not ``1.0``); identifiers are read with `numeric.as_int`."""
    return isinstance(value, int) and not isinstance(value, bool)


def identity(payload: Any, conveyor_field: str = "conveyorID") -> tuple[int, int] | None:
    """(robot, conveyor) when the payload carries both as integral numbers (``1.0`` is 1)."""
    if not isinstance(payload, dict):
        return None
    robot = as_int(payload.get("robot"))
    conveyor = as_int(payload.get(conveyor_field))
    if robot is None or conveyor is None:
        return None
    return robot, conveyor


#: (command, schema file) -> its checker, compiled once per process for every reader (engine,
#: client, replay); a spec that differs (another profile's, a test's) gets its own
_COMPILED: dict[tuple[int, str], SchemaChecker] = {}


#: what a message holds besides its record and command: spec, payload, issues, error (None), deviations
_Content = tuple[MessageSpec | None, Any, tuple[SchemaIssue, ...], None, tuple[Deviation, ...]]


class MessageReader:
    """Parses and validates frames of one profile, with caches keyed by payload bytes."""

    def __init__(self, profile: Profile, *, cache_limit: int = CACHE_LIMIT, fill: Fill | None = None) -> None:
        """``fill``: the native module's (`wire.frame.Fill`), to make messages of bytes read before."""
        self._profile = profile
        self._checkers: dict[int, SchemaChecker] = {}
        self._parsed: dict[bytes, tuple[Any, PayloadError | None]] = {}
        #: (command, payload bytes) -> what a message of them holds besides its record
        self._read: dict[tuple[int, bytes], _Content] = {}
        self._new: Callable[..., Message] = new_message if fill is None else partial(fill, Message)
        self._limit = cache_limit

    @property
    def contents(self) -> dict[tuple[int, bytes], _Content]:
        """(command, payload bytes) -> what a message of them holds besides its record and command
        (spec, payload, issues, None, deviations): the messages read before (the check engine's lane
        reads it; never changed but by `read`)."""
        return self._read

    def checker(self, spec: MessageSpec) -> SchemaChecker:
        checker = self._checkers.get(spec.command)
        if checker is None:
            # compiled once per process and spec: every reader (engine, client, replay) shares it
            key = (spec.command, spec.schema_file)
            checker = _COMPILED.get(key)
            if checker is None or (checker.spec is not spec and checker.spec != spec):
                checker = _COMPILED[key] = SchemaChecker(spec)
            self._checkers[spec.command] = checker
        return checker

    def read(self, record: Record, item: Frame | PayloadError) -> Message:
        if type(item) is Frame:
            hit = self._read.get((item.command, item.payload))
            if hit is not None:  # the same bytes read before: the same message but for its record
                return self._new(record, item.command, *hit)
            msg = self._message(record, item)
            if msg.error is None:
                if len(self._read) >= self._limit:
                    self._read.clear()
                self._read[(item.command, item.payload)] = (msg.spec, msg.payload, msg.issues, None, msg.deviations)
            return msg
        return self._message(record, item)

    def _message(self, record: Record, item: Frame | PayloadError) -> Message:
        if isinstance(item, PayloadError):
            return Message(record, item.command, self._profile.messages.get(item.command), None, (), item)
        command = item.command
        spec = self._profile.messages.get(command)
        payload, error = self.parse(item)
        if error is not None:
            return Message(record, command, spec, None, (), error)
        if spec is None:
            return Message(record, command, None, payload)
        try:
            if self.checker(spec).accepts(payload):
                verdict = VALID
            else:
                # a rejected payload is read again with the json module (exact integers beyond
                # 64 bits) and explained by jsonschema
                payload = parse_payload(item)[0]
                verdict = self.checker(spec).judge_rejected(payload)
        except RecursionError:  # validators recurse with the payload's nesting
            verdict = Verdict((TOO_DEEP,))
        return Message(record, command, spec, payload, verdict.issues, deviations=verdict.deviations)

    def parse(self, frame: Frame) -> tuple[Any, PayloadError | None]:
        """The frame's payload parsed, or why it is not JSON (`parse_payload`'s verdict), cached by its
        bytes: a payload seen before is not parsed again (the result is shared: never mutate it)."""
        data = frame.payload
        if not data:
            return None, None
        hit = self._parsed.get(data)
        if hit is not None:
            return hit
        try:
            result: tuple[Any, PayloadError | None] = (orjson.loads(data), None)
        except orjson.JSONDecodeError:
            # orjson is stricter than the decoder's json module in corners (lone surrogates,
            # integers beyond 64 bits); the json module has the last word and the precise message
            try:
                result = parse_payload(frame)
            except RecursionError:  # deeper than the json module's recursion allows
                result = (
                    None,
                    PayloadNotJson(
                        frame.offset,
                        frame.raw,
                        "JSON text",
                        "arrays or objects nested too deeply to parse",
                        frame.command,
                    ),
                )
        if len(self._parsed) >= self._limit:
            self._parsed.clear()
        self._parsed[data] = result
        return result
