"""Where records come from: a file of ours (MCAP) or a capture (pcap, pcapng), by content.

`read_records(path, profile)` looks at the first bytes, not at the file name, so that a
capture saved as ``.cap`` or a recording renamed still reads.  An unreadable or unknown file is
a `UsageError` (exit 2) with one line; a truncated MCAP yields what it holds and warns.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Final, Literal

from ..errors import UsageError
from ..protocol.catalog import Profile
from ..recording.layout import MCAP_MAGIC
from ..trace.records import Record

PCAP_MAGICS: Final = frozenset(
    {
        b"\xa1\xb2\xc3\xd4",
        b"\xd4\xc3\xb2\xa1",  # microseconds, both byte orders
        b"\xa1\xb2\x3c\x4d",
        b"\x4d\x3c\xb2\xa1",
    }
)  # nanoseconds
PCAPNG_MAGIC: Final = b"\x0a\x0d\x0d\x0a"  #: section header block type
GZIP_MAGIC: Final = b"\x1f\x8b"  #: a gzip-compressed capture (scapy reads it)

Kind = Literal["mcap", "pcap", "pcapng"]


def file_kind(path: str | Path) -> Kind:
    """What a file holds, from its first bytes; UsageError when unreadable or unknown."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            head = f.read(8)
    except IsADirectoryError:
        raise UsageError(f"cannot read {path}: it is a directory") from None
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror or exc}") from None
    if head.startswith(MCAP_MAGIC[:5]):
        return "mcap"
    if head[:4] in PCAP_MAGICS:
        return "pcap"
    if head[:4] == PCAPNG_MAGIC:
        return "pcapng"
    if head[:2] == GZIP_MAGIC:
        return "pcap"
    what = "it is empty" if not head else f"it starts with {head.hex(' ')}"
    raise UsageError(f"cannot read {path}: not an MCAP recording, pcap or pcapng capture ({what})")


def read_records(path: str | Path, profile: Profile) -> Iterator[Record]:
    """Every record of a recording or capture, in the order observed, with its seq numbers."""
    kind = file_kind(path)
    if kind == "mcap":
        from ..recording.reader import read_mcap

        return read_mcap(path)
    from .pcap import read_capture

    return read_capture(path, profile)
