"""The recording proxy: the relay, its link to the recorder process, the feed format between them
and the recorder's fast path.
"""
