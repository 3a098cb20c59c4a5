"""The wire: the binary envelope of a frame (header, command word, length, CRC-32), its codec and
resynchronisation, and the check that a payload is JSON.
"""
