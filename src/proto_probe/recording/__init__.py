"""MCAP recordings: the layout, the writer (a chunked file with a fast path), and the reader."""
