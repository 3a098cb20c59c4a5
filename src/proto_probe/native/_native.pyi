from typing import Any, TypeVar

from typing_extensions import Buffer

DONE: int
MORE: int
SLOW: int
CHANNEL: int
CHECK: int
FULL: int
_T = TypeVar("_T")

MAX_DEPTH: int
MAX_INT_DIGITS: int
PCAP_MAX_CAPLEN: int

def add_frames(
    data: Buffer,
    pos: int,
    table: Buffer,
    raw_channel: int,
    max_payload: int,
    log_time: int,
    seq: int,
    chunk: bytearray,
    indexes: list[bytearray | None],
    chunk_size: int,
    /,
) -> tuple[int, int, int, int]: ...
def json_valid(data: Buffer, /) -> bool: ...
def crc32(data: Buffer, value: int = 0, /) -> int: ...
def pcap_scan(
    data: Buffer, pos: int, big_endian: bool, nano: bool, linktype: int, out: list[tuple[Any, ...]], /
) -> int: ...
def frame_row(t: float, conn: int, dir: str, head: str, payload: Buffer, seq: int, /) -> str | None: ...
def cut_frames(data: Buffer, max_payload: int, /) -> tuple[int, list[tuple[int, int, bytes, bool]]]: ...
def pcapng_scan(
    data: Buffer, pos: int, big_endian: bool, interfaces: list[tuple[int, int]], out: list[tuple[Any, ...]], /
) -> int: ...
def fill(cls: type[_T], /, *values: object) -> _T: ...
