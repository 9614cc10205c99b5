"""Strict dict → dataclass for configs read from JSON: an unknown key is a typo, not a default."""
from __future__ import annotations

from dataclasses import fields


def check_keys(cls, d: dict, what: str) -> None:
    """Raise ValueError naming the unknown keys of `d` (and the known ones) for dataclass `cls`."""
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"{what}: unknown key(s) {unknown}; known keys are {sorted(known)}")


def from_dict(cls, d: dict, what: str):
    check_keys(cls, d, what)
    return cls(**d)
