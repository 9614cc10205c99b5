"""Frozen text encoders that turn a semantic graph into node features."""
from .encoder import NodeFeatures, TextEncoder

__all__ = ["NodeFeatures", "TextEncoder"]
