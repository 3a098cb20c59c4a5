"""The rule kinds of the registry (`@rule_kind`); conformance/<profile>/rules.yaml instantiates them."""
