"""proto-probe catalog: list every message of a profile."""

from __future__ import annotations

import argparse
import json

from ..protocol.catalog import MessageSpec, hexword
from ._common import add_profile_option, profile_of

HELP = "list every message of the profile: command word, spec name, kind, paired replies, schema"


def configure(parser: argparse.ArgumentParser) -> None:
    add_profile_option(parser)
    parser.add_argument("--json", action="store_true", help="one JSON document instead of a table")


def _replies(spec: MessageSpec) -> str:
    if spec.replies_by is not None:
        key, mapping = spec.replies_by
        return ", ".join(f"{hexword(r)} if {key}={v}" for v, r in sorted(mapping.items()))
    if spec.kind != "request":
        return ""
    return ", ".join(hexword(r) for r in spec.replies) or "none"


def run(args: argparse.Namespace) -> int:
    profile = profile_of(args)
    if args.json:
        doc = {
            "profile": profile.name,
            "description": profile.description,
            "messages": [
                {
                    "command": m.hex,
                    "name": m.name,
                    "kind": m.kind,
                    "replies": [hexword(r) for r in m.all_replies],
                    **(
                        {
                            "replies_by": {
                                "field": m.replies_by[0],
                                "map": {str(k): hexword(v) for k, v in m.replies_by[1].items()},
                            }
                        }
                        if m.replies_by
                        else {}
                    ),
                    "schema": f"schemas/{m.schema_file}",
                    "section": m.section,
                    "title": m.title,
                    **({"moves_robot": True} if m.moves_robot else {}),
                    **({"note": m.note} if m.note else {}),
                }
                for m in profile
            ],
        }
        print(json.dumps(doc, indent=2, ensure_ascii=False))
        return 0
    rows = [(m.hex, m.name, m.kind, _replies(m), f"schemas/{m.schema_file}") for m in profile]
    header = ("command", "name", "kind", "replies", "schema")
    widths = [max(len(r[i]) for r in [*rows, header]) for i in range(len(header))]
    for row in [header, *rows]:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip())
    print(f"{len(rows)} messages in profile {profile.name}")
    return 0
