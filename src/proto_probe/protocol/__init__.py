"""The protocol as data: a firmware profile (command words, kinds, schemas), message validation,
the domain of valid input and the one numeric comparison policy.
"""
