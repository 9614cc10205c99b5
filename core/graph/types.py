"""Data classes of the semantic graph: motion node, action nodes, specific nodes, typed edges."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

# GraphMotion's 12 edge types (PropBank roles + motion-action + the rest), in its index order.
EDGE_TYPES: list[str] = [
    "ARG0", "ARG1", "ARG2", "ARG3", "ARG4",
    "ARGM-LOC", "ARGM-MNR", "ARGM-TMP", "ARGM-DIR", "ARGM-ADV",
    "MA", "OTHERS",
]
EDGE_INDEX: dict[str, int] = {name: i for i, name in enumerate(EDGE_TYPES)}

# Relations between two actions in `SemanticGraph.order`.
ORDER_THEN = "then"
ORDER_WHILE = "while"

Span = tuple[int, int]


@dataclass(frozen=True)
class MotionNode:
    """The whole description: node 0 of every graph."""

    text: str
    span: Span


@dataclass
class SpecificNode:
    """An attribute of one action (agent, body part, direction, ...): its role is the edge type."""

    role: str
    text: str
    span: Span
    is_subject: bool = False   # the sentence's subject (ARG0, or ARG1 of a passive), shared by actions

    def __post_init__(self) -> None:
        if self.role not in EDGE_INDEX:
            raise ValueError(f"unknown role {self.role!r}; expected one of {EDGE_TYPES}")

    def to_dict(self) -> dict[str, Any]:
        return {"role": self.role, "text": self.text, "span": list(self.span), "is_subject": self.is_subject}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "SpecificNode":
        return cls(role=d["role"], text=d["text"], span=(int(d["span"][0]), int(d["span"][1])),
                   is_subject=bool(d.get("is_subject", False)))


@dataclass
class ActionNode:
    """One local action: a movement verb (phrasal particle kept) with its own specifics."""

    verb: str                      # lemma, phrasal kept: "sit down"
    text: str                      # the verb's words as written: "sits down"
    span: Span                     # characters of `text`'s words in the sentence (first to last)
    specifics: list[SpecificNode] = field(default_factory=list)
    local_description: str = ""    # "a person sits down slowly"
    verb_spans: list[Span] = field(default_factory=list)  # each verb word's characters (for pooling)

    def to_dict(self) -> dict[str, Any]:
        return {
            "verb": self.verb,
            "text": self.text,
            "span": list(self.span),
            "verb_spans": [list(s) for s in self.verb_spans],
            "specifics": [s.to_dict() for s in self.specifics],
            "local_description": self.local_description,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "ActionNode":
        span = (int(d["span"][0]), int(d["span"][1]))
        return cls(
            verb=d["verb"],
            text=d["text"],
            span=span,
            specifics=[SpecificNode.from_dict(s) for s in d.get("specifics", [])],
            local_description=d.get("local_description", ""),
            verb_spans=[(int(a), int(b)) for a, b in d.get("verb_spans", [span])],
        )


@dataclass
class Edge:
    """A typed edge between two entries of `SemanticGraph.nodes` (by index)."""

    src: int
    dst: int
    type: str

    def to_dict(self) -> dict[str, Any]:
        return {"src": self.src, "dst": self.dst, "type": self.type}


@dataclass
class SemanticGraph:
    """Motion node (the sentence) + action nodes (temporal order) + their specific nodes.

    `nodes` = [motion] + actions + specifics (node 0 = motion). Edges: motion -> action (MA) and
    action -> specific (the specific's role). `order` holds (a, b, "then" | "while") over action
    indices: a happens before b, or a and b overlap.
    """

    text: str
    actions: list[ActionNode] = field(default_factory=list)
    order: list[tuple[int, int, str]] = field(default_factory=list)
    truncated: bool = False        # True when the input was cut to MAX_WORDS words

    @property
    def specifics(self) -> list[SpecificNode]:
        return [s for a in self.actions for s in a.specifics]

    @property
    def motion(self) -> MotionNode:
        return MotionNode(self.text, (0, len(self.text)))

    @property
    def nodes(self) -> list[Any]:
        """[motion] + actions + specifics: the order of node features and edge indices."""
        return [self.motion] + list(self.actions) + self.specifics

    @property
    def num_nodes(self) -> int:
        return 1 + len(self.actions) + sum(len(a.specifics) for a in self.actions)

    @property
    def node_kinds(self) -> list[int]:
        """0 motion, 1 action, 2 specific, aligned with `nodes`."""
        n_spec = sum(len(a.specifics) for a in self.actions)
        return [0] + [1] * len(self.actions) + [2] * n_spec

    @property
    def edges(self) -> list[Edge]:
        out: list[Edge] = []
        k = len(self.actions)
        s_index = 1 + k
        for i, action in enumerate(self.actions):
            out.append(Edge(0, 1 + i, "MA"))
            for spec in action.specifics:
                out.append(Edge(1 + i, s_index, spec.role))
                s_index += 1
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "text": self.text,
            "actions": [a.to_dict() for a in self.actions],
            "order": [[a, b, rel] for a, b, rel in self.order],
            "edges": [e.to_dict() for e in self.edges],
            "truncated": self.truncated,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "SemanticGraph":
        return cls(
            text=d["text"],
            actions=[ActionNode.from_dict(a) for a in d.get("actions", [])],
            order=[(int(a), int(b), str(rel)) for a, b, rel in d.get("order", [])],
            truncated=bool(d.get("truncated", False)),
        )
