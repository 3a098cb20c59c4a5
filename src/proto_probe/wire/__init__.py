"""The wire: the binary envelope of a frame (header, command word, length, CRC-32), its codec and
resynchronisation, and payload JSON (parsed strictly, checked without raising, encoded compactly):
every byte-level and JSON fact, once.  Imports nothing of the package.
"""
