"""Firmware profiles as data: command words, spec names, kinds, reply pairing and schemas.

A profile is a folder ``conformance/<name>/`` with ``profile.yaml``; its schemas live in
``schemas/``.  Adding a firmware line (e.g. the 0x82xx renumbering) is new data, not new code.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from functools import cache, cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import yaml

from ..errors import UsageError
from .resources import conformance_dir, load_yaml, schemas_dir

if TYPE_CHECKING:  # jsonschema is imported when a schema is first used (not by decode)
    from jsonschema import Draft202012Validator
    from jsonschema.exceptions import ValidationError

Kind = Literal["request", "reply", "push"]
DEFAULT_PROFILE = "rtl-22.07"


def hexword(command: int) -> str:
    """The canonical spelling of a command word: ``0x4802`` (upper-case digits)."""
    return f"0x{command:04X}"


@dataclass(frozen=True, slots=True)
class SchemaIssue:
    """One schema violation: where in the payload, and what is wrong."""

    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}" if self.path else self.message


@dataclass(frozen=True)
class MessageSpec:
    """One message of a profile."""

    command: int
    name: str
    kind: Kind
    schema_file: str
    schema: Mapping[str, Any] = field(repr=False)
    section: str = ""
    title: str = ""
    note: str = ""
    replies: tuple[int, ...] = ()
    #: (field, {value: reply}) when the reply depends on a request field (0x4820's type)
    replies_by: tuple[str, Mapping[Any, int]] | None = None
    moves_robot: bool = False
    conveyor_fields: tuple[str, ...] = ("conveyorID",)
    #: request fields that say which thing the request is about: leaving one out is an error,
    #: leaving out any other documented field only a deviation (validation.py)
    identity_fields: tuple[str, ...] = ()

    @property
    def hex(self) -> str:
        return hexword(self.command)

    @property
    def all_replies(self) -> tuple[int, ...]:
        """Every reply command that may answer this request, whatever its payload."""
        if self.replies_by is None:
            return self.replies
        return tuple(sorted(set(self.replies_by[1].values())))

    @property
    def answered(self) -> bool:
        return bool(self.all_replies)

    def replies_for(self, payload: Any) -> tuple[int, ...]:
        """The reply command(s) documented for this request payload ((), if none)."""
        if self.replies_by is None:
            return self.replies
        key, mapping = self.replies_by
        value = payload.get(key) if isinstance(payload, dict) else None
        if isinstance(value, bool) or not isinstance(value, int | float):
            return ()
        reply = mapping.get(int(value)) if value == int(value) else None
        return () if reply is None else (reply,)

    @cached_property
    def validator(self) -> Draft202012Validator:
        from jsonschema import Draft202012Validator

        return Draft202012Validator(self.schema)

    @cached_property
    def properties(self) -> frozenset[str]:
        """Top-level property names documented for this message."""
        return frozenset(self.schema.get("properties", {}))

    def validate(self, payload: Any) -> list[SchemaIssue]:
        """Every schema violation of ``payload``, most specific first, in a stable order."""
        errors = sorted(self.validator.iter_errors(payload), key=_error_order)
        return [SchemaIssue(_path(e), e.message) for e in errors]


def _error_order(error: ValidationError) -> tuple[str, str]:
    return (_path(error), error.message)


def _path(error: ValidationError) -> str:
    return ".".join(str(p) for p in error.absolute_path)


@dataclass(frozen=True)
class Profile:
    """A firmware profile: its messages and the wire settings it documents."""

    name: str
    description: str
    folder: Path
    messages: Mapping[int, MessageSpec]
    settings: Mapping[str, Any] = field(repr=False)

    def __iter__(self) -> Iterator[MessageSpec]:
        return iter(self.messages.values())

    def __contains__(self, command: object) -> bool:
        return command in self.messages

    def get(self, command: int) -> MessageSpec | None:
        return self.messages.get(command)

    def name_of(self, command: int) -> str | None:
        spec = self.messages.get(command)
        return None if spec is None else spec.name

    @cached_property
    def by_name(self) -> Mapping[str, MessageSpec]:
        return {m.name.upper(): m for m in self.messages.values()}

    def lookup(self, text: str) -> tuple[int, MessageSpec | None]:
        """A command given by its spec name or as any 16-bit word in hex (``0x2001``, ``2001``): the word, and
        its message when the profile knows it; UsageError for an unknown name or a word outside 0x0000-0xFFFF."""
        word = text.strip()
        spec = self.by_name.get(word.upper())
        if spec is not None:
            return spec.command, spec
        digits = word[2:] if word[:2].lower() == "0x" else word
        if not digits or any(c not in "0123456789abcdefABCDEF" for c in digits):
            raise UsageError(
                f"unknown command {text!r}: expected a command word like 0x4802 or a spec name of profile {self.name}"
            )
        command = int(digits, 16)
        if command > 0xFFFF:
            raise UsageError(f"command word out of range: expected 0x0000-0xFFFF, got {text!r}")
        return command, self.messages.get(command)

    def resolve(self, text: str) -> MessageSpec:
        """A command given as hex (``0x4802``, ``4802``) or by its spec name; UsageError if unknown."""
        word = text.strip()
        spec = self.by_name.get(word.upper())
        if spec is not None:
            return spec
        try:
            command = int(word, 16)
        except ValueError:
            raise UsageError(
                f"unknown command {text!r}: expected a command word like 0x4802 or a spec name of profile {self.name}"
            ) from None
        spec = self.messages.get(command)
        if spec is None:
            raise UsageError(f"unknown command {text!r}: not in profile {self.name}")
        return spec

    @property
    def max_payload(self) -> int:
        return int(self.settings.get("wire", {}).get("max_payload", 65535))

    @property
    def reply_timeout(self) -> float:
        return float(self.settings.get("reply_timeout_s", 2.0))

    @property
    def heartbeat(self) -> Mapping[str, Any]:
        return dict(self.settings.get("heartbeat", {}))

    def data_file(self, name: str) -> Path:
        """A further data file of this profile (rules, scenarios), by its file name."""
        return self.folder / name


def available_profiles() -> list[str]:
    root = conformance_dir()
    return sorted(p.parent.name for p in root.glob("*/profile.yaml"))


@cache
def load_profile(name: str = DEFAULT_PROFILE) -> Profile:
    """Load a profile by name; UsageError when there is no such profile or it is malformed."""
    folder = conformance_dir() / name
    path = folder / "profile.yaml"
    if not path.is_file():
        known = ", ".join(available_profiles()) or "none"
        raise UsageError(f"unknown profile {name!r}: known profiles are {known}")
    try:
        data = load_yaml(path.read_text(encoding="utf-8"))
        messages = {m.command: m for m in (_message(entry) for entry in data["messages"])}
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise UsageError(f"profile {name!r} is malformed ({path}): {exc}") from exc
    settings = {k: v for k, v in data.items() if k != "messages"}
    return Profile(data.get("profile", name), data.get("description", ""), folder, messages, settings)


def _message(entry: Mapping[str, Any]) -> MessageSpec:
    schema_file = str(entry["schema"])
    schema = json.loads((schemas_dir() / schema_file).read_text(encoding="utf-8"))
    replies_by = None
    if "replies_by" in entry:
        rb = entry["replies_by"]
        replies_by = (str(rb["field"]), {int(k): int(v) for k, v in rb["map"].items()})
    conveyor_fields = tuple(entry.get("conveyor_fields", ("conveyorID",)))
    properties = schema.get("properties", {})
    default_identity = [f for f in ("robot", *conveyor_fields) if f in properties]
    identity_fields = tuple(entry.get("identity_fields", default_identity))
    if not set(identity_fields) <= set(properties):
        raise ValueError(
            f"{entry['command']:#06x}: identity_fields {sorted(set(identity_fields) - set(properties))} "
            "are not properties of its schema"
        )
    return MessageSpec(
        command=int(entry["command"]),
        name=str(entry["name"]),
        kind=entry["kind"],
        schema_file=schema_file,
        schema=schema,
        section=str(entry.get("section", "")),
        title=str(entry.get("title", "")),
        note=str(entry.get("note", "")),
        replies=tuple(int(r) for r in entry.get("replies", ())),
        replies_by=replies_by,
        moves_robot=bool(entry.get("moves_robot", False)),
        conveyor_fields=conveyor_fields,
        identity_fields=identity_fields,
    )
