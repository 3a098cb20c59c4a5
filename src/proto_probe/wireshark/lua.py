"""Generate the Wireshark Lua dissector of a profile: the template ``nrc.lua`` with the catalog filled in.

The template holds the dissector's logic (framing, CRC-32, desegmentation, heuristic, pairing);
this module only writes the profile's facts as Lua literals into its ``@@NAME@@`` slots. Every
slot must be filled and nothing else of the template is touched, so the output is the template
plus data.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from importlib import resources
from typing import Final

from ..protocol.catalog import MessageSpec, Profile, hexword
from ..trace.pairing import IDENTITY_FIELDS
from ..wire.frame import SYNC

TEMPLATE: Final = "nrc.lua"  #: the template's file name, beside this module
_SLOT: Final = re.compile(r"@@([A-Z_0-9]+)@@")
#: the ports claimed when a profile names none (wire-format.md's connections)
DEFAULT_PORTS: Final = (6000, 6001, 7000, 5000)


def template_text() -> str:
    """The Lua template, as shipped with the package."""
    return resources.files(__package__).joinpath(TEMPLATE).read_text(encoding="utf-8")


def lua_string(text: str) -> str:
    """``text`` as a Lua string literal (UTF-8 kept as is; quotes, backslashes and controls escaped)."""
    out = []
    for ch in text:
        if ch in '\\"':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\{ord(ch):03d}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _lua_words(words: Iterable[int]) -> str:
    return "{" + ", ".join(hexword(w) for w in words) + "}"


def _lua_strings(items: Iterable[str]) -> str:
    return "{" + ", ".join(lua_string(s) for s in items) + "}"


def _message(spec: MessageSpec) -> str:
    parts = [f"name = {lua_string(spec.name)}", f"kind = {lua_string(spec.kind)}"]
    if spec.replies_by is not None:
        key, mapping = spec.replies_by
        table = ", ".join(f"[{value}] = {hexword(reply)}" for value, reply in sorted(mapping.items()))
        parts.append(f"replies_by = {{{lua_string(key)}, {{{table}}}}}")
    elif spec.replies:
        parts.append(f"replies = {_lua_words(spec.replies)}")
    title = " ".join(spec.title.split())
    return f"    [{spec.hex}] = {{{', '.join(parts)}}},  -- {title}".rstrip()


def wireshark_ports(profile: Profile) -> tuple[int, ...]:
    """The TCP ports the dissector claims: the profile's ``wireshark_ports``, else the documented four."""
    ports = profile.settings.get("wireshark_ports")
    return tuple(int(p) for p in ports) if ports else DEFAULT_PORTS


def conveyor_fields(profile: Profile) -> tuple[str, ...]:
    """Every payload field of the profile that names a conveyor, in catalog order."""
    return tuple(dict.fromkeys(f for spec in profile for f in spec.conveyor_fields))


def slots(profile: Profile, version: str) -> Mapping[str, str]:
    """The Lua text of each template slot."""
    return {
        "PROFILE": profile.name,
        "PROFILE_STR": lua_string(profile.name),
        "VERSION": version,
        "SYNC0": f"0x{SYNC[0]:02X}",
        "SYNC1": f"0x{SYNC[1]:02X}",
        "MAX_PAYLOAD": str(profile.max_payload),
        "PORTS": lua_string(",".join(str(p) for p in wireshark_ports(profile))),
        "MESSAGES": "\n".join(_message(spec) for spec in sorted(profile, key=lambda s: s.command)),
        "CONVEYOR_FIELDS": _lua_strings(conveyor_fields(profile)),
        "IDENTITY_FIELDS": _lua_strings(IDENTITY_FIELDS),
    }


def dissector_lua(profile: Profile, version: str, template: str | None = None) -> str:
    """The Lua dissector of ``profile`` (``version``: the tool's, named in the file's header)."""
    text = template_text() if template is None else template
    values = slots(profile, version)
    missing = sorted(set(_SLOT.findall(text)) - set(values))
    if missing:
        raise ValueError(f"template slots without a value: {', '.join(missing)}")
    return _SLOT.sub(lambda m: values[m.group(1)], text)
