"""Field captures: pcap/pcapng reading, TCP reassembly, connection flows, and
`sources.read_records`, which reads any supported file.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy import lazy_exports

if TYPE_CHECKING:
    from .flows import CaptureFlows
    from .pcap import read_capture
    from .reassembly import Reassembler
    from .sources import file_kind, read_records

#: where each export lives: imported on first use, so that importing one module of the package loads
#: that module alone (a command's start-up)
_HOMES = {
    "CaptureFlows": "flows",
    "read_capture": "pcap",
    "Reassembler": "reassembly",
    "file_kind": "sources",
    "read_records": "sources",
}

__getattr__, __dir__ = lazy_exports(__name__, _HOMES, globals())

__all__ = [
    "CaptureFlows",
    "Reassembler",
    "file_kind",
    "read_capture",
    "read_records",
]
