"""Zenoh messaging: key expressions, message dataclasses and codec, election."""
