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
A schema using any other keyword is validated by jsonschema alone, never wrongly accepted.
A test holds the fast verdict equal to jsonschema's over generated payloads.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Final

import fastjsonschema

from .catalog import MessageSpec, SchemaIssue

DRAFT7: Final = "http://json-schema.org/draft-07/schema#"

#: keywords that carry no constraint, dropped before compiling
_ANNOTATIONS: Final = frozenset({"$schema", "$id", "$comment", "title", "description", "examples", "default"})
#: keywords whose draft-07 meaning is the same as 2020-12's
_SAME: Final = frozenset({"type", "enum", "const", "required", "minimum", "maximum", "exclusiveMinimum",
                          "exclusiveMaximum", "minItems", "maxItems", "minLength", "maxLength",
                          "multipleOf", "uniqueItems", "minProperties", "maxProperties"})
_SUBSCHEMA: Final = frozenset({"additionalProperties", "not"})
_SUBSCHEMA_LIST: Final = frozenset({"anyOf", "allOf", "oneOf"})

EMPTY_PAYLOAD_ISSUE: Final = SchemaIssue("", "empty payload: expected a JSON object")


class Untranslatable(ValueError):
    """A schema keyword the fast path does not translate: jsonschema validates alone."""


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
    """A compiled draft-07 validator for ``schema``, or None when it cannot be translated."""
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
    out = {k: closed(v) if k in ("items", "prefixItems", "additionalProperties", "anyOf", "allOf", "oneOf")
           else v for k, v in schema.items()}
    if "properties" in schema:
        out["properties"] = {name: closed(sub) for name, sub in schema["properties"].items()}
        out["additionalProperties"] = False
    return out


class SchemaChecker:
    """Validates payloads of one message: a fast accept, jsonschema's messages on rejection."""

    __slots__ = ("_fast", "_spec", "_wants_object")

    def __init__(self, spec: MessageSpec) -> None:
        self._spec = spec
        self._fast = compile_fast(spec.schema)
        self._wants_object = spec.schema.get("type") == "object"

    def accepts(self, payload: Any) -> bool:
        """The fast verdict: True when the payload is valid."""
        fast = self._fast
        if fast is None:
            return bool(self._spec.validator.is_valid(payload))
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
