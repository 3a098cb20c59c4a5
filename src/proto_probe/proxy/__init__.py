"""The recording proxy: the relay, its link to the recorder process, the feed format between them
and the recorder's fast path.
"""

from __future__ import annotations

from .relay import Relay
from .thread import RunningProxy, running_proxy

__all__ = [
    "Relay",
    "RunningProxy",
    "running_proxy",
]
