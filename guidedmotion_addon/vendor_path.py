"""Makes the copies of `core` and `blender_ops` inside the installed extension importable.

The extension zip carries them under `vendor/` (scripts/build_extension.py); in a source checkout
they are importable from the repository root already and there is no `vendor/` folder.
"""
from __future__ import annotations

import os
import sys

VENDOR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "vendor")


def add():
    if os.path.isdir(VENDOR) and VENDOR not in sys.path:
        sys.path.insert(0, VENDOR)


def remove():
    while VENDOR in sys.path:
        sys.path.remove(VENDOR)
