"""Checking: the rule engine, the registry of rule kinds, the parameter-group state model and the
findings and report they produce.
"""
