"""Frame codec of the controller protocol: pure, no sockets, no clocks.

Byte layout of one frame (all integers big-endian)::

    offset  size  field
    0       2     sync      0x4E 0x66 ("Nf")
    2       2     length    N, the number of PAYLOAD bytes only
    4       2     command   command word, e.g. 0x4802
    6       N     payload   UTF-8 JSON text, may be empty; a trailing "\\n" counts in N
    6+N     4     crc       CRC-32 (zlib.crc32) over bytes 2 .. 6+N-1 (length, command, payload)

`FrameDecoder` is fed bytes in any chunking and returns `Frame` objects and typed
`DecodeError` values.  Every input byte ends up in exactly one of them: a frame covers
``[offset, offset + size)``, an error covers ``[offset, offset + len(raw))``.  The result does
not depend on how the input was chunked.

On a failed frame candidate (length over the limit, CRC mismatch, truncated at end of
stream) the decoder drops the sync byte and rescans; the failed candidate and any bytes up to
the next sync are reported as one error, so a corrupted frame yields one finding, not two.
"""

from __future__ import annotations

import json
import json.encoder
import struct
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Final, Literal, Protocol, overload

SYNC: Final = b"Nf"
HEADER: Final = struct.Struct(">2sHH")  #: sync, length, command
LENGTH_COMMAND: Final = struct.Struct(">HH")  #: the header after the sync, where the CRC's bytes begin
CRC: Final = struct.Struct(">I")  #: the trailer: CRC-32 of length, command and payload
HEADER_SIZE: Final = HEADER.size  #: 6: sync + length + command
OVERHEAD: Final = HEADER.size + CRC.size  #: 10: header + CRC
MAX_PAYLOAD: Final = 65535  #: the format's own limit (16-bit length)
MAX_RUN: Final = 65536 + OVERHEAD  #: longest error span reported before it is split

_COMMAND_AT: Final = slice(HEADER_SIZE - 2, HEADER_SIZE)  #: the command word's bytes in a frame
_SYNC0: Final = SYNC[0]
_SYNC1: Final = SYNC[1]


@dataclass(frozen=True, slots=True)
class Frame:
    """One well-formed frame: its command word and raw payload bytes."""

    command: int
    payload: bytes = b""
    #: absolute stream offset where the frame started (-1 when not decoded from a stream)
    offset: int = field(default=-1, compare=False)

    @property
    def size(self) -> int:
        return OVERHEAD + len(self.payload)

    @property
    def raw(self) -> bytes:
        """The exact bytes of the frame on the wire (encoding is deterministic)."""
        return encode(self.command, self.payload)

    @classmethod
    def from_wire(cls, raw: bytes | bytearray | memoryview, offset: int = -1) -> Frame:
        """The frame whose exact wire bytes are ``raw`` (one whole frame; sync, length and CRC not checked)."""
        return cls(int.from_bytes(raw[_COMMAND_AT], "big"), bytes(raw[HEADER_SIZE : -CRC.size]), offset)


def encode(command: int, payload: bytes | str = b"") -> bytes:
    """Return the wire bytes of one frame."""
    if isinstance(payload, str):
        payload = payload.encode("utf-8")
    if not 0 <= command <= 0xFFFF:
        raise ValueError(f"command word out of range: expected 0x0000-0xFFFF, got {command:#x}")
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload too long: expected at most {MAX_PAYLOAD} bytes, got {len(payload)}")
    return wire_bytes(command, payload)


def wire_bytes(command: int, payload: bytes) -> bytes:
    """`encode` without its argument checks, for a frame known to be valid (one decoded from the wire)."""
    body = LENGTH_COMMAND.pack(len(payload), command) + payload
    return SYNC + body + CRC.pack(zlib.crc32(body))


def header_at(buf: bytes | bytearray | memoryview, pos: int = 0) -> tuple[int, int]:
    """``(length, command)`` of the header at ``pos`` (`HEADER_SIZE` bytes there; the sync is not checked)."""
    length, command = LENGTH_COMMAND.unpack_from(buf, pos + len(SYNC))
    return length, command


def is_whole_frame(buf: bytes | bytearray, pos: int, max_payload: int = MAX_PAYLOAD) -> bool:
    """Whether a complete frame starts at ``pos``: sync, a length within ``max_payload``, a valid CRC."""
    if buf[pos : pos + len(SYNC)] != SYNC or pos + HEADER_SIZE > len(buf):
        return False
    length = header_at(buf, pos)[0]
    end = pos + OVERHEAD + length
    return (
        length <= max_payload
        and end <= len(buf)
        and zlib.crc32(buf[pos + len(SYNC) : end - CRC.size]) == CRC.unpack_from(buf, end - CRC.size)[0]
    )


@dataclass(frozen=True, slots=True)
class DecodeError:
    """Bytes that did not form a valid frame.  Covers ``raw`` at stream ``offset``."""

    offset: int
    raw: bytes
    expected: str
    actual: str
    kind: ClassVar[str] = "error"
    title: ClassVar[str] = "decode error"

    @property
    def size(self) -> int:
        return len(self.raw)

    @property
    def message(self) -> str:
        return f"{self.title}: expected {self.expected}, got {self.actual}"

    def __str__(self) -> str:
        return f"{self.message} at offset {self.offset} ({len(self.raw)} bytes)"


@dataclass(frozen=True, slots=True)
class GarbageSkipped(DecodeError):
    """Bytes skipped while hunting for the sync bytes."""

    kind: ClassVar[str] = "garbage"
    title: ClassVar[str] = "no sync"


@dataclass(frozen=True, slots=True)
class LengthExceeded(DecodeError):
    """A header declaring more payload than the configured limit."""

    kind: ClassVar[str] = "length"
    title: ClassVar[str] = "length over limit"


@dataclass(frozen=True, slots=True)
class CrcMismatch(DecodeError):
    """A complete frame whose CRC does not match its contents."""

    kind: ClassVar[str] = "crc"
    title: ClassVar[str] = "CRC mismatch"


@dataclass(frozen=True, slots=True)
class Truncated(DecodeError):
    """A frame cut off by the end of the stream."""

    kind: ClassVar[str] = "truncated"
    title: ClassVar[str] = "truncated frame"


@dataclass(frozen=True, slots=True)
class PayloadError(DecodeError):
    """A frame with a valid envelope whose payload is not UTF-8 JSON text."""

    command: int = 0
    kind: ClassVar[str] = "payload"
    title: ClassVar[str] = "invalid payload"

    @property
    def frame(self) -> Frame:
        return Frame.from_wire(self.raw, self.offset)


@dataclass(frozen=True, slots=True)
class PayloadNotUtf8(PayloadError):
    kind: ClassVar[str] = "utf8"
    title: ClassVar[str] = "payload not UTF-8"


@dataclass(frozen=True, slots=True)
class PayloadNotJson(PayloadError):
    kind: ClassVar[str] = "json"
    title: ClassVar[str] = "payload not JSON"


#: every decode error class by its `kind`: the names a recording stores and a frame rule's ``errors`` lists
ERROR_CLASSES: Final[Mapping[str, type[DecodeError]]] = {
    cls.kind: cls
    for cls in (
        DecodeError,
        GarbageSkipped,
        LengthExceeded,
        CrcMismatch,
        Truncated,
        PayloadError,
        PayloadNotUtf8,
        PayloadNotJson,
    )
}

#: what a decoder returns: a frame, or the bytes that did not form one
Decoded = Frame | DecodeError


def header_command(error: DecodeError) -> int | None:
    """The command word of a failed frame candidate whose header is readable."""
    if isinstance(error, PayloadError):
        return error.command
    raw = error.raw
    if isinstance(error, CrcMismatch | LengthExceeded | Truncated) and len(raw) >= HEADER_SIZE and raw[:2] == SYNC:
        return header_at(raw)[1]
    return None


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not JSON")


#: strict JSON: NaN, Infinity and -Infinity are not JSON; one decoder, built once
_JSON = json.JSONDecoder(parse_constant=_reject_constant)


def parse_payload(frame: Frame) -> tuple[Any, PayloadError | None]:
    """Parse a frame's payload as strict JSON (no NaN/Infinity).

    Returns ``(value, None)`` or ``(None, error)``; an empty payload is ``(None, None)``.
    Never raises: a payload nested deeper than the parser can follow is reported as not JSON.
    """
    if not frame.payload:
        return None, None
    try:
        text = frame.payload.decode("utf-8")
    except UnicodeDecodeError as exc:
        return None, PayloadNotUtf8(
            frame.offset,
            frame.raw,
            "UTF-8 text",
            f"byte {frame.payload[exc.start]:#04x} at {exc.start}",
            frame.command,
        )
    try:
        return _JSON.decode(text), None
    except ValueError as exc:
        return None, PayloadNotJson(frame.offset, frame.raw, "JSON text", _json_problem(exc), frame.command)
    except RecursionError:
        return None, PayloadNotJson(frame.offset, frame.raw, "JSON text", "nesting too deep to parse", frame.command)


def _json_problem(exc: ValueError) -> str:
    if isinstance(exc, json.JSONDecodeError):
        return f"{exc.msg} at char {exc.pos}"
    return str(exc)


#: what `json_text` does with NaN and ±Infinity, which JSON cannot spell: ``"reject"`` raises ValueError
#: (what is sent on the wire must be JSON), ``"write"`` writes them as Python does (``NaN``, ``Infinity``)
NanPolicy = Literal["reject", "write"]


def json_text(value: Any, *, nan: NanPolicy) -> str:
    """Compact JSON text of ``value``, keys in the order given, non-ASCII as itself: the form of every
    payload we send, every JSON document we record and every payload we print.

    What ``json.dumps(value, separators=(",", ":"), ensure_ascii=False, allow_nan=...)`` writes, by the
    same C encoder without the encoder object and closures ``json.dumps`` builds on every call (a third
    of its time for a ``decode --format jsonl`` row)."""
    allow_nan = nan == "write"
    if _C_ENCODER is None or isinstance(value, str):
        return json.dumps(value, separators=(",", ":"), ensure_ascii=False, allow_nan=allow_nan)
    return "".join(_C_ENCODER({}, _NOT_JSON, _ENCODE_STR, None, ":", ",", False, False, allow_nan)(value, 0))


#: the json module's C encoder factory (None where _json is not built) and its arguments
_C_ENCODER: Any = getattr(json.encoder, "c_make_encoder", None)
_ENCODE_STR: Any = json.encoder.encode_basestring
_NOT_JSON: Any = json.JSONEncoder().default


def json_bytes(value: Any, *, nan: NanPolicy) -> bytes:
    """`json_text` in UTF-8."""
    return json_text(value, nan=nan).encode("utf-8")


def payload_bytes(payload: Any) -> bytes:
    """The wire form of a payload to send: nothing for None, else its JSON (NaN rejected: the peer parses
    strict JSON, as `parse_payload` does)."""
    if payload is None:
        return b""
    return json_bytes(payload, nan="reject")


@dataclass(slots=True)
class _Run:
    """An open error span starting at the decoder's current position."""

    cls: type[DecodeError]
    expected: str
    actual: str
    #: where to look for the next sync: 1 past a failed sync, 0 for plain garbage
    skip: int = 1


_CONTINUED = _Run(GarbageSkipped, "sync 4E66", "no sync within the span limit", 0)


Bytes = bytes | bytearray | memoryview


class FrameCut(Protocol):
    """The native frame cutter: ``(data, max_payload)`` -> (where it stopped, [(offset, command, payload,
    certainly JSON)]): the whole frames with sync, length within the limit and CRC right at the start of
    ``data`` (`FrameDecoder.cut`); ``(data, max_payload, frame_cls, base, out, record)`` -> (where it
    stopped, how many): those frames up to the first one not certainly JSON, made as ``frame_cls(command,
    payload, base + offset)`` and appended to ``out``, each wrapped as ``record_cls(seq + i, t, conn, dir,
    frame)`` when ``record`` is (record_cls, seq, t, conn, dir) (`FrameDecoder.cut_into`)."""

    @overload
    def __call__(self, data: Bytes, max_payload: int, /) -> tuple[int, list[tuple[int, int, bytes, bool]]]: ...
    @overload
    def __call__(
        self,
        data: Bytes,
        max_payload: int,
        frame_cls: type,
        base: int,
        out: list[Any],
        record: tuple[Any, ...] | None,
        /,
    ) -> tuple[int, int]: ...


#: the native module's ``fill(cls, *values)``: an instance of a slotted class holding ``values`` in its
#: slots' order, made without ``__init__`` (a frozen dataclass's is most of the cost of a frame, a
#: record or a message); handed in by the shells that load it, like ``FrameCut``
Fill = Callable[..., Any]


class FrameDecoder:
    """Streaming decoder: ``feed(bytes)`` and ``close()`` return frames and decode errors.

    ``max_payload`` is the length limit (the format's own 65535 by default; one vendor page
    says 2000).  With ``check_payload`` a frame whose payload is not UTF-8 JSON comes out as a
    `PayloadError` (carrying the frame) instead of a `Frame`.
    """

    __slots__ = ("_base", "_buf", "_check_payload", "_closed", "_max_payload", "_max_run", "_run")

    def __init__(self, max_payload: int = MAX_PAYLOAD, *, check_payload: bool = False, max_run: int = MAX_RUN) -> None:
        if not 0 <= max_payload <= MAX_PAYLOAD:
            raise ValueError(f"max_payload must be 0..{MAX_PAYLOAD}, got {max_payload}")
        if max_run < 2:
            raise ValueError(f"max_run must be at least 2, got {max_run}")
        self._max_payload = max_payload
        self._check_payload = check_payload
        self._max_run = max_run
        self._buf = bytearray()
        self._base = 0
        self._run: _Run | None = None
        self._closed = False

    @property
    def offset(self) -> int:
        """Absolute offset of the first byte not yet reported."""
        return self._base

    @property
    def pending(self) -> int:
        """Bytes buffered and not yet reported in a frame or an error."""
        return len(self._buf)

    @property
    def idle(self) -> bool:
        """Nothing buffered and no error span open: the next byte fed starts afresh."""
        return not self._buf and self._run is None

    def skip(self, n: int) -> None:
        """``n`` bytes of the stream were decoded elsewhere, as whole frames (a fast path); only while
        `idle`.  The offsets reported after them count them."""
        if n < 0 or not self.idle:
            raise ValueError(f"skip({n}) of a decoder that is not idle or backwards")
        self._base += n

    def cut(
        self, data: bytes | bytearray | memoryview, cut_frames: FrameCut
    ) -> tuple[int, list[tuple[int, int, bytes, bool]], list[Decoded]] | None:
        """`feed` with a cutter of whole valid frames (`wire.streams`: the native one) taking them first
        when the decoder is idle: (the offset of ``data``, the cutter's frames, the items `feed`
        gives for the bytes after them); None when it took none (`feed` it is), and always for a
        decoder that checks payloads itself (``check_payload``: the cutter's frames are unchecked)."""
        if self._buf or self._run is not None or self._closed or not data or self._check_payload:
            return None
        end, frames = cut_frames(data, self._max_payload)
        if not frames:
            return None
        base = self._base
        self._base += end
        return base, frames, self.feed(data[end:]) if end < len(data) else []

    def cut_into(
        self, data: Bytes, cut_frames: FrameCut, base: int, out: list[Any], record: tuple[Any, ...] | None
    ) -> list[Decoded] | None:
        """`cut`, the frames the cutter takes made by it as `Frame`s (offsets shifted by ``base``) and
        appended to ``out`` (wrapped per ``record``: `FrameCut`), up to the first one not certainly
        JSON; returns the items `feed` gives for the bytes after them, or None when it took none
        (nothing appended: `feed` it is)."""
        if self._buf or self._run is not None or self._closed or not data or self._check_payload:
            return None
        end, count = cut_frames(data, self._max_payload, Frame, base + self._base, out, record)
        if not count:
            return None
        self._base += end
        return self.feed(data[end:]) if end < len(data) else []

    def feed(self, data: bytes | bytearray | memoryview) -> list[Decoded]:
        if self._closed:
            raise RuntimeError("feed() after close()")
        if not data:
            return []
        if self._buf:
            self._buf += data
            buf: bytes | bytearray = self._buf
        else:
            buf = bytes(data)
        out: list[Decoded] = []
        pos = self._scan(buf, False, out)
        if buf is self._buf:
            del self._buf[:pos]
        else:
            self._buf = bytearray(buf[pos:])
        self._base += pos
        return out

    def close(self) -> list[Decoded]:
        """End of stream: report whatever is still buffered."""
        if self._closed:
            return []
        self._closed = True
        out: list[Decoded] = []
        pos = self._scan(self._buf, True, out)
        self._base += pos
        self._buf = bytearray()
        return out

    def _scan(self, buf: bytes | bytearray, eof: bool, out: list[Decoded]) -> int:
        n = len(buf)
        pos = 0
        base = self._base
        max_payload = self._max_payload
        max_run = self._max_run
        crc32 = zlib.crc32
        view = memoryview(buf)
        try:
            while pos < n:
                run = self._run
                if run is not None:
                    nxt = buf.find(SYNC, pos + run.skip)
                    if 0 <= nxt < pos + max_run:
                        end = nxt
                    elif nxt >= 0 or eof or n - pos > max_run:
                        # no sync within max_run bytes (known for sure), or end of stream
                        end = min(n, pos + max_run)
                    else:
                        break
                    if end == pos:  # a continued span that ended exactly at the cap
                        self._run = None
                        continue
                    out.append(run.cls(base + pos, bytes(buf[pos:end]), run.expected, run.actual))
                    self._run = None if end == nxt or (end == n and eof) else _CONTINUED
                    pos = end
                    continue
                if buf[pos] != _SYNC0 or (pos + 1 < n and buf[pos + 1] != _SYNC1):
                    self._run = _Run(GarbageSkipped, "sync 4E66", f"byte {buf[pos]:02X}", 0)
                    continue
                if n - pos < HEADER_SIZE:
                    if not eof:
                        break
                    self._run = _Run(Truncated, "a 6-byte header", f"{n - pos} bytes before end of stream")
                    continue
                length, command = LENGTH_COMMAND.unpack_from(buf, pos + 2)
                if length > max_payload:
                    self._run = _Run(LengthExceeded, f"length <= {max_payload}", str(length))
                    continue
                end = pos + OVERHEAD + length
                if end > n:
                    if not eof:
                        break
                    self._run = _Run(Truncated, f"{OVERHEAD + length} bytes", f"{n - pos} before end of stream")
                    continue
                crc = CRC.unpack_from(buf, end - 4)[0]
                calc = crc32(view[pos + 2 : end - 4])
                if calc != crc:
                    self._run = _Run(CrcMismatch, f"{calc:#010x}", f"{crc:#010x}")
                    continue
                frame = Frame(command, bytes(buf[pos + HEADER_SIZE : end - 4]), base + pos)
                if self._check_payload and frame.payload:
                    _, err = parse_payload(frame)
                    out.append(err if err is not None else frame)
                else:
                    out.append(frame)
                pos = end
        finally:
            view.release()
        return pos
