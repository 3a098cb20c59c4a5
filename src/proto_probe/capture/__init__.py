"""Field captures: pcap/pcapng reading, TCP reassembly, connection flows, and
`sources.read_records`, which reads any supported file.
"""

from __future__ import annotations

from .flows import CaptureFlows
from .pcap import read_capture
from .reassembly import Reassembler
from .sources import file_kind, read_records

__all__ = [
    "CaptureFlows",
    "Reassembler",
    "file_kind",
    "read_capture",
    "read_records",
]
