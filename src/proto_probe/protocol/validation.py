"""Fast schema validation with jsonschema's precise messages.

The profile's schemas are JSON Schema 2020-12; jsonschema validates them exactly but spends about
100 us on a typical reply.  The checker validates every frame of a recording, so the hot path
asks a compiled validator (fastjsonschema, ~4 us) whether the payload is valid, and only a payload
it rejects goes through jsonschema's ``iter_errors`` for the messages users read.  jsonschema
stays the judge: when the two disagree on a rejected payload, jsonschema's verdict wins.

fastjsonschema speaks draft-07, so the schema is translated first; the keywords the profile's
schemas use (``type``, ``enum``, ``properties``, ``required``, ``additionalProperties``,
``minimum``/``maximum``, ``minItems``/``maxItems``, ``prefixItems``/``items``) translate one to one:
2020-12's ``prefixItems`` + ``items`` are draft-07's ``items`` (array form) + ``additionalItems``.
``if``/``then``/``else`` (conditional fields, 0x4804's detectSrc) are the same in both drafts.
A schema using any other keyword is validated by jsonschema alone, never wrongly accepted.
A test holds the fast verdict equal to jsonschema's over generated payloads.

Requests are judged by what the spec documents.  Their schema files are the documented shape
(every field required, nothing else allowed); what a client must get right is less: the
*accepted* form (`accepted_form`) keeps the types, ranges and enums but requires only the
message's identity fields (robot, conveyorID, posNum, type...: which thing the request is about)
and allows undocumented fields.  A request breaking the accepted form has *issues* (errors);
one that only differs from the documented shape has *deviations* (`Deviation`: a documented
field left out, an undocumented one added), which the rules report as warnings.  Replies and
pushes have issues only.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable, Collection, Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final, Literal

import fastjsonschema

from ..errors import InputError
from .catalog import MessageSpec, SchemaIssue
from .numeric import without_path

if TYPE_CHECKING:  # jsonschema is imported when a payload is first rejected (or a schema has no fast path)
    from jsonschema import Draft202012Validator
    from jsonschema.exceptions import ValidationError

DRAFT7: Final = "http://json-schema.org/draft-07/schema#"

#: keywords that carry no constraint, dropped before compiling
_ANNOTATIONS: Final = frozenset({"$schema", "$id", "$comment", "title", "description", "examples", "default"})
#: keywords whose draft-07 meaning is the same as 2020-12's
_SAME: Final = frozenset(
    {
        "type",
        "enum",
        "const",
        "required",
        "minimum",
        "maximum",
        "exclusiveMinimum",
        "exclusiveMaximum",
        "minItems",
        "maxItems",
        "minLength",
        "maxLength",
        "multipleOf",
        "uniqueItems",
        "minProperties",
        "maxProperties",
    }
)
_SUBSCHEMA: Final = frozenset({"additionalProperties", "not", "if", "then", "else"})
_SUBSCHEMA_LIST: Final = frozenset({"anyOf", "allOf", "oneOf"})

EMPTY_PAYLOAD_ISSUE: Final = SchemaIssue("", "empty payload: expected a JSON object")


class Untranslatable(InputError, ValueError):
    """A schema keyword the fast path does not translate (input it cannot use): jsonschema
    validates alone.  Never leaves `compile_fast`."""


def to_draft7(schema: Any) -> Any:
    """The draft-07 equivalent of a 2020-12 schema built from the keywords above."""
    if isinstance(schema, bool):
        return schema
    if not isinstance(schema, Mapping):
        raise Untranslatable(f"schema must be an object or a boolean, got {type(schema).__name__}")
    out: dict[str, Any] = {}
    for key, value in schema.items():
        if key in _ANNOTATIONS:
            continue
        if key in _SAME:
            out[key] = value
        elif key == "properties":
            out[key] = {name: to_draft7(sub) for name, sub in value.items()}
        elif key in _SUBSCHEMA:
            out[key] = to_draft7(value)
        elif key in _SUBSCHEMA_LIST:
            out[key] = [to_draft7(sub) for sub in value]
        elif key == "prefixItems":
            out["items"] = [to_draft7(sub) for sub in value]
        elif key == "items":
            if "prefixItems" in schema:
                out["additionalItems"] = to_draft7(value)
            else:
                out["items"] = to_draft7(value)
        else:
            raise Untranslatable(f"keyword {key!r} has no draft-07 translation here")
    return out


def compile_fast(schema: Mapping[str, Any]) -> Callable[[Any], Any] | None:
    """A compiled draft-07 validator for ``schema``, or None when it cannot be translated.

    Compiling costs about a millisecond a schema (most of a small check's time), so a validator is
    compiled once per process for each distinct schema text: a long-running process checking many
    files (``pytest --proto-probe-check``, the fuzz campaign) compiles the profile once."""
    try:
        text = json.dumps(schema, sort_keys=True, separators=(",", ":"))
    except (TypeError, ValueError):  # a value JSON cannot hold (a YAML date, mixed key types): not cached
        return _compile(schema)
    return _compiled(text)


@functools.lru_cache(maxsize=1024)
def _compiled(text: str) -> Callable[[Any], Any] | None:
    return _compile(json.loads(text))


def _compile(schema: Mapping[str, Any]) -> Callable[[Any], Any] | None:
    try:
        translated = to_draft7(schema)
    except Untranslatable:
        return None
    if isinstance(translated, dict):
        translated = {"$schema": DRAFT7, **translated}
    return fastjsonschema.compile(translated)


def closed(schema: Any) -> Any:
    """The schema with every object that names its properties closed to others: a payload
    valid against it carries no undocumented field (the quick answer for REPLY-EXTRA-FIELD)."""
    if isinstance(schema, list):
        return [closed(s) for s in schema]
    if not isinstance(schema, Mapping):
        return schema
    out = {
        k: closed(v) if k in ("items", "prefixItems", "additionalProperties", "anyOf", "allOf", "oneOf") else v
        for k, v in schema.items()
    }
    if "properties" in schema:
        out["properties"] = {name: closed(sub) for name, sub in schema["properties"].items()}
        out["additionalProperties"] = False
    return out


def accepted_form(schema: Any, identity: Collection[str] = (), *, root: bool = True) -> Any:
    """What a request must get right: ``schema`` with no ``required`` but the top-level
    ``identity`` fields, and open to undocumented fields at every level.  Types, ranges and enums
    stay; ``if`` conditions stay as written (only what they demand, ``then``/``else``, relaxes);
    ``anyOf``/``oneOf`` branches stay as written (relaxing them could change which one matches)."""
    if isinstance(schema, list):
        return [accepted_form(s, identity, root=False) for s in schema]
    if not isinstance(schema, Mapping):
        return schema
    out: dict[str, Any] = {}
    for key, value in schema.items():
        if key == "required":
            kept = [name for name in value if root and name in identity]
            if kept:
                out[key] = kept
        elif key == "additionalProperties" and value is False:
            continue
        elif key == "properties":
            out[key] = {name: accepted_form(sub, identity, root=False) for name, sub in value.items()}
        elif key in ("items", "prefixItems", "additionalProperties", "then", "else", "allOf"):
            out[key] = accepted_form(value, identity, root=False)
        else:
            out[key] = value
    return out


DeviationKind = Literal["missing", "undocumented"]


@dataclass(frozen=True, slots=True)
class Deviation:
    """Where a request differs from its documented shape without breaking what it must get right."""

    location: tuple[str | int, ...]  #: the field: object keys and list indexes from the payload's root
    kind: DeviationKind  #: "missing": a documented field left out; "undocumented": one added

    @property
    def path(self) -> str:
        """The field, dotted like a `SchemaIssue`'s path (``conveyor.speed``, ``detectSrc.visinoID``)."""
        return ".".join(str(p) for p in self.location)

    def __str__(self) -> str:
        return f"{self.path} left out" if self.kind == "missing" else f"{self.path} not documented"


def deviations(validator: Draft202012Validator, payload: Any, identity: Collection[str] = ()) -> tuple[Deviation, ...]:
    """The documented shape's ``required`` and ``additionalProperties`` violations of ``payload``
    (missing identity fields aside: those are errors of the accepted form), sorted by path."""
    found: set[Deviation] = set()

    def visit(errors: Iterable[ValidationError]) -> None:
        for e in errors:
            where = tuple(e.absolute_path)
            if e.validator == "required" and isinstance(e.instance, dict):
                found.update(
                    Deviation((*where, name), "missing")
                    for name in e.validator_value
                    if name not in e.instance and not (not where and name in identity)
                )
            elif e.validator == "additionalProperties" and isinstance(e.instance, dict):
                documented = e.schema.get("properties", {})
                found.update(Deviation((*where, name), "undocumented") for name in e.instance if name not in documented)

    visit(validator.iter_errors(payload))
    return tuple(sorted(found, key=lambda d: (d.path, d.kind)))


def without_undocumented(payload: Any, found: Iterable[Deviation]) -> Any:
    """``payload`` with the undocumented fields among ``found`` removed (a copy where it changes)."""
    out = payload
    for d in found:
        if d.kind == "undocumented":
            out = without_path(out, d.location)
    return out


@dataclass(frozen=True, slots=True)
class Verdict:
    """A payload judged: its errors and, for a request, its deviations from the documented shape."""

    issues: tuple[SchemaIssue, ...] = ()
    deviations: tuple[Deviation, ...] = ()


VALID: Final = Verdict()


class SchemaChecker:
    """Validates payloads of one message: a fast accept, jsonschema's messages on rejection.

    `accepts`/`issues` judge against the schema file as written (a request's documented shape);
    `judge` splits a request's differences into issues (the accepted form's) and deviations.
    """

    __slots__ = ("_accepted", "_accepted_fast", "_accepted_schema", "_fast", "_request", "_spec", "_wants_object")

    def __init__(self, spec: MessageSpec) -> None:
        self._spec = spec
        self._fast = compile_fast(spec.schema)
        self._wants_object = spec.schema.get("type") == "object"
        self._request = spec.kind == "request"
        accepted = accepted_form(spec.schema, spec.identity_fields) if self._request else spec.schema
        self._accepted_schema = accepted
        self._accepted: Draft202012Validator | None = None  #: built when a payload is first rejected
        self._accepted_fast = compile_fast(accepted) if self._request else self._fast

    @property
    def spec(self) -> MessageSpec:
        return self._spec

    def accepts(self, payload: Any) -> bool:
        """The fast verdict: True when the payload is valid against the schema as written."""
        return self._fast_ok(self._fast, payload, self._spec)

    @staticmethod
    def _fast_ok(fast: Callable[[Any], Any] | None, payload: Any, exact: MessageSpec | Draft202012Validator) -> bool:
        if fast is None:  # jsonschema alone (``exact``: a spec, whose validator is built on first use)
            validator = exact.validator if isinstance(exact, MessageSpec) else exact
            return bool(validator.is_valid(payload))
        try:
            fast(payload)
        except fastjsonschema.JsonSchemaException:
            return False
        return True

    def issues(self, payload: Any) -> tuple[SchemaIssue, ...]:
        """Every violation of ``payload`` (``()`` when valid), in jsonschema's words."""
        if self.accepts(payload):
            return ()
        return self.explain(payload)

    def explain(self, payload: Any) -> tuple[SchemaIssue, ...]:
        """jsonschema's issues for a payload the fast path rejected (() if jsonschema accepts it)."""
        if payload is None and self._wants_object:
            return (EMPTY_PAYLOAD_ISSUE,)
        return tuple(self._spec.validate(payload))

    def judge(self, payload: Any) -> Verdict:
        """Issues and deviations of ``payload``; the fast path answers for a documented-shape payload."""
        if self.accepts(payload):
            return VALID
        return self.judge_rejected(payload)

    def judge_rejected(self, payload: Any) -> Verdict:
        """`judge` for a payload `accepts` rejected (replies: the issues; requests: both kinds)."""
        if not self._request or (payload is None and self._wants_object):
            return Verdict(self.explain(payload))
        issues: tuple[SchemaIssue, ...] = ()
        if self._accepted is None:
            from jsonschema import Draft202012Validator

            self._accepted = Draft202012Validator(self._accepted_schema)
        accepted = self._accepted
        if not self._fast_ok(self._accepted_fast, payload, accepted):
            errors = sorted(accepted.iter_errors(payload), key=lambda e: (_dotted(e), e.message))
            issues = tuple(SchemaIssue(_dotted(e), e.message) for e in errors)
        return Verdict(issues, deviations(self._spec.validator, payload, self._spec.identity_fields))


def _dotted(error: ValidationError) -> str:
    return ".".join(str(p) for p in error.absolute_path)
