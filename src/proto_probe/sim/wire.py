"""The sim's receiving side: `FrameDecoder` plus resynchronisation on evidence.

A stray sync in garbage (``... 4E 66 4E 66 00 16``) reads as a header declaring thousands of
payload bytes; a plain decoder then waits for them and swallows every real frame that follows,
so the client's requests go unanswered until it gives up.  `ResyncDecoder` watches the bytes the
decoder holds back: once a complete frame with a valid CRC sits inside them, the header before
it cannot have been real, and the bytes up to that frame are reported as skipped garbage.  Pure,
no IO; every byte still ends up in exactly one frame or error.
"""

from __future__ import annotations

import dataclasses

from ..wire.frame import MAX_PAYLOAD, SYNC, Decoded, FrameDecoder, GarbageSkipped, is_whole_frame


def first_valid_frame(buf: bytes | bytearray, start: int = 1, max_payload: int = MAX_PAYLOAD) -> int | None:
    """Where the first complete, CRC-valid frame at or after ``start`` begins, if any."""
    pos = buf.find(SYNC, start)
    while pos >= 0:
        if is_whole_frame(buf, pos, max_payload):
            return pos
        pos = buf.find(SYNC, pos + 1)
    return None


class ResyncDecoder:
    """A `FrameDecoder` (payload JSON checked) that never stalls on a bogus header."""

    __slots__ = ("_base", "_check_payload", "_decoder", "_max_payload", "_tail")

    def __init__(self, max_payload: int = MAX_PAYLOAD, *, check_payload: bool = True) -> None:
        self._max_payload = max_payload
        self._check_payload = check_payload
        self._decoder = FrameDecoder(max_payload, check_payload=check_payload)
        self._base = 0  #: stream offset where the current decoder started
        self._tail = bytearray()  #: the bytes the decoder holds back (its last `pending` bytes)

    def _shift(self, item: Decoded) -> Decoded:
        return dataclasses.replace(item, offset=item.offset + self._base) if self._base else item

    def feed(self, data: bytes) -> list[Decoded]:
        out = [self._shift(e) for e in self._decoder.feed(data)]
        pending = self._decoder.pending
        if not pending:
            self._tail = bytearray()
            return out
        self._tail += data
        del self._tail[:-pending]
        found = first_valid_frame(self._tail, 1, self._max_payload)
        if found is None:
            return out
        offset = self._base + self._decoder.offset
        out.append(
            GarbageSkipped(
                offset,
                bytes(self._tail[:found]),
                "a frame as long as its header declares",
                f"a valid frame {found} bytes further: resynchronised there",
            )
        )
        rest = bytes(self._tail[found:])
        self._decoder = FrameDecoder(self._max_payload, check_payload=self._check_payload)
        self._base = offset + found
        self._tail = bytearray()
        out.extend(self.feed(rest))
        return out

    def close(self) -> list[Decoded]:
        return [self._shift(e) for e in self._decoder.close()]
