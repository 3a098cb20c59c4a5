"""Test helpers: builders of traces, captures and sessions, peers on 127.0.0.1, the CLI runner."""
