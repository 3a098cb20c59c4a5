"""Certification: a run of scenarios, Hypothesis exploration and robustness cases against a
controller, with its options, plan, expected state, safety gate, strategies and client.
"""
