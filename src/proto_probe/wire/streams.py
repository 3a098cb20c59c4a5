"""One direction's byte stream decoded for an observer: frames and errors, never an exception.

`StreamDecoder` is a `FrameDecoder` whose frames have their payload checked (not UTF-8 JSON:
`PayloadNotUtf8` / `PayloadNotJson`, carrying the command) in a way that cannot raise: a
payload nested too deeply for the JSON parser (``[[[[...``) is a `PayloadNotJson` too, where
``parse_payload`` alone would raise `RecursionError` and stop the observer.  ``base`` shifts the
offsets, for a decoder restarted after a gap in a capture.

``certainly_json`` is an optional quick first test of a payload (the native module's
``json_valid``, handed in by the shells that load it: the wire imports no native code); it
answers True only for a payload that is certainly JSON, so it makes checking faster and never
changes a result.  ``cut_frames`` (the native module's, handed in the same way) cuts the whole
valid frames at the start of the bytes fed to an idle decoder, with that test's answer for each;
the decoder takes over where it stops, so the items are those the decoder alone gives; ``fill``
(the same module's) makes those frames without the frozen constructor.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import partial
from typing import Any

import orjson

from .frame import Decoded, Fill, Frame, FrameCut, FrameDecoder, PayloadNotJson, parse_payload

#: True only for a payload that certainly is JSON (False: not sure, the Python checks decide)
JsonCheck = Callable[[bytes], bool]

#: (Fill and FrameCut are `wire.frame`'s)
__all__ = ["Fill", "FrameCut", "JsonCheck", "StreamDecoder", "check_payload", "checked"]


def check_payload(frame: Frame, certainly_json: JsonCheck | None = None) -> Decoded:
    """The frame, or the `PayloadError` its payload makes of it."""
    if not frame.payload:
        return frame
    if certainly_json is not None and certainly_json(frame.payload):  # certainly JSON (not sure: below)
        return frame
    try:  # the fast path: valid JSON, as almost every payload is
        orjson.loads(frame.payload)
        return frame
    except orjson.JSONDecodeError:
        # orjson is stricter than the json module in corners (lone surrogates, integers beyond
        # 64 bits, its nesting limit): parse_payload has the last word and the precise message
        pass
    try:
        _, error = parse_payload(frame)
    except RecursionError:
        error = PayloadNotJson(frame.offset, frame.raw, "JSON text", "nesting too deep to parse", frame.command)
    return frame if error is None else error


def checked(items: list[Decoded], certainly_json: JsonCheck | None = None) -> list[Decoded]:
    """A decoder's items with each frame's payload checked (`check_payload`)."""
    return [check_payload(i, certainly_json) if type(i) is Frame else i for i in items]


class StreamDecoder:
    """``feed(bytes)`` / ``close()`` -> frames and decode errors, offsets counted from ``base``."""

    __slots__ = ("_certainly_json", "_cut", "_decoder", "_frame", "_makes", "base")

    def __init__(
        self,
        max_payload: int,
        base: int = 0,
        *,
        certainly_json: JsonCheck | None = None,
        cut_frames: FrameCut | None = None,
        fill: Fill | None = None,
    ) -> None:
        self._decoder = FrameDecoder(max_payload)
        self._certainly_json = certainly_json
        self._cut = cut_frames
        #: makes the frames `cut_frames` cuts (the native ``fill``, when handed in: the same frames)
        self._frame: Callable[[int, bytes, int], Frame] = Frame if fill is None else partial(fill, Frame)
        #: with the native ``fill`` too, the native cutter makes the frames itself (`feed_into`)
        self._makes = cut_frames is not None and fill is not None
        self.base = base

    @property
    def pending(self) -> int:
        return self._decoder.pending

    def feed_into(self, data: bytes | memoryview, out: list[Any], record: tuple[Any, ...] | None) -> list[Decoded]:
        """`feed`, its first frames (those the native cutter makes: whole, valid, certainly JSON) appended
        to ``out`` (each wrapped as ``record`` says: `wire.frame.FrameCut`), the items after them
        returned; without the native cutter and ``fill`` every item is returned."""
        if self._makes:
            assert self._cut is not None
            rest = self._decoder.cut_into(data, self._cut, self.base, out, record)
            if rest is None:  # it took none: the Python decoder reads them all
                rest = self._decoder.feed(data)
            return self._finish(rest) if rest else rest
        return self.feed(data)

    def feed(self, data: bytes | memoryview) -> list[Decoded]:
        decoder = self._decoder
        if self._makes:  # the frames the cutter makes, then the items after them
            made: list[Decoded] = []
            made += self.feed_into(data, made, None)
            return made
        if self._cut is not None:
            cut = decoder.cut(data, self._cut)
            if cut is not None:
                base, frames, rest = cut
                base += self.base
                check, make = self._certainly_json, self._frame
                out: list[Decoded] = [
                    make(c, p, base + off) if certain else check_payload(make(c, p, base + off), check)
                    for off, c, p, certain in frames
                ]
                if rest:
                    out += self._finish(rest)
                return out
        items = decoder.feed(data)
        return self._finish(items) if items else items

    def close(self) -> list[Decoded]:
        return self._finish(self._decoder.close())

    def _finish(self, items: list[Decoded]) -> list[Decoded]:
        out = checked(items, self._certainly_json)
        if self.base:
            out = [dataclasses.replace(i, offset=i.offset + self.base) for i in out]
        return out
