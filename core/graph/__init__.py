"""Semantic graph of a motion description: motion node, action nodes, specific nodes, typed edges."""
from .clean import MAX_WORDS
from .parser import parse, parse_many
from .types import EDGE_INDEX, EDGE_TYPES, ActionNode, Edge, MotionNode, SemanticGraph, SpecificNode

__all__ = [
    "EDGE_TYPES", "EDGE_INDEX", "MAX_WORDS", "ActionNode", "Edge", "MotionNode", "SemanticGraph", "SpecificNode",
    "parse", "parse_many",
]
