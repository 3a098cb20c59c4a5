"""The Wireshark dissector of a profile: Lua text generated from the catalog (`lua.dissector_lua`).

Pure: a profile in, the text of one Lua file out; the Lua itself is a template kept as data
(``nrc.lua`` beside this module), the catalog (command words, spec names, kinds, reply pairing,
conveyor fields, ports) is filled in from the profile.
"""

from __future__ import annotations

from .lua import dissector_lua

__all__ = ["dissector_lua"]
