"""proto-probe: conformance test harness and recorder for the NRC conveyor-tracking protocol."""

__version__ = "0.1.0"
