"""The observed session: records (frames, decode errors, connection events), messages read from
them, request/reply pairing and the stream observer that numbers records.
"""
