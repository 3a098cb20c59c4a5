"""proto-probe: conformance test harness and recorder for the NRC conveyor-tracking protocol.

The small public API, for scripts and test suites that use proto-probe as a library::

    import proto_probe as pp

    profile = pp.load_profile()                          # rtl-22.07: catalog, schemas, rules
    engine = pp.RuleEngine(profile)
    findings = [f for r in pp.read_records("session.mcap", profile) for f in engine.feed(r)]
    findings += engine.finish()

    with pp.running_sim(faults=("reply-wrong-type",)) as sim:   # the reference controller
        ...                                              # sim.host, sim.port

The names are loaded when first used (PEP 562; for static types import them from their
subpackage), so that ``import proto_probe`` stays cheap for
the command line and the lowest layers can read ``__version__`` without importing the upper
ones.  Each subpackage's ``__init__`` exports its own public names (`ls src/proto_probe`: the
layers, ARCHITECTURE.md).
"""

from __future__ import annotations

from .lazy import lazy_exports

__version__ = "0.1.0"

#: public name -> the module that defines it
_API = {
    "encode": "wire.frame",
    "Frame": "wire.frame",
    "FrameDecoder": "wire.frame",
    "DecodeError": "wire.frame",
    "Profile": "protocol.catalog",
    "load_profile": "protocol.catalog",
    "Record": "trace.records",
    "Direction": "trace.records",
    "ConnEvent": "trace.records",
    "RuleEngine": "check.engine",
    "Finding": "check.findings",
    "Report": "check.findings",
    "check_files": "check.files",
    "read_records": "capture.sources",
    "McapWriter": "recording.writer",
    "read_mcap": "recording.reader",
    "running_sim": "sim.server",
    "running_proxy": "proxy.thread",
    "Certification": "certify.run",
    "run_replay": "replay.run",
    "UsageError": "errors",
}

__all__ = [
    "Certification",
    "ConnEvent",
    "DecodeError",
    "Direction",
    "Finding",
    "Frame",
    "FrameDecoder",
    "McapWriter",
    "Profile",
    "Record",
    "Report",
    "RuleEngine",
    "UsageError",
    "__version__",
    "check_files",
    "encode",
    "load_profile",
    "read_mcap",
    "read_records",
    "run_replay",
    "running_proxy",
    "running_sim",
]


__getattr__, __dir__ = lazy_exports(__name__, _API, globals())
