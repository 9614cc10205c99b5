"""Relation-aware graph attention over semantic graphs (paper §3.2, Eq. 6-9) and guiding weights.

    Wh_i   = W x_i                                            (shared projection, Eq. 6)
    e_ij   = LeakyReLU_0.2( M^T [Wh_i || Wh_j] + 0.01 * M_r(ij)^T [Wh_i || Wh_j] )   (Eq. 7)
    a_ij   = softmax_j e_ij   over N(i) + {i}                 (Eq. 8; self-loop, no relation term)
    v_i    = ELU( sum_j a_ij Wh_j ) + S x_i                   (Eq. 9, skip; S = identity when sizes match)

M is shared by all edges; M_r is picked by the edge type's one-hot (GraphMotion's 12 types).
Edges are used in both directions (motion <-> action <-> specific), as GraphMotion's adjacency
is symmetric, so a motion node attends to its actions and each action to its specifics and motion.
The guiding weight of action k is a_{motion, action k}: the share of the motion node's attention
that goes to that action (the rest stays on the motion node's self-loop).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from core.graph.types import EDGE_INDEX, EDGE_TYPES

KIND_MOTION, KIND_ACTION, KIND_SPECIFIC, KIND_PAD = 0, 1, 2, -1
RELATION_WEIGHT = 0.01


@dataclass
class GraphBatch:
    """Graphs of different sizes padded to N nodes: node 0 motion, 1..K actions, then specifics."""

    x: torch.Tensor           # (B, N, D) float
    edge_type: torch.Tensor   # (B, N, N) long, EDGE_TYPES index, -1 = no edge
    node_kind: torch.Tensor   # (B, N) long: 0 motion, 1 action, 2 specific, -1 padding
    mask: torch.Tensor        # (B, N) bool, True = real node
    texts: list | None = None  # per graph, each node's text (core.models.words.node_texts), for the word bag

    @property
    def n_actions(self) -> torch.Tensor:
        return (self.node_kind == KIND_ACTION).sum(dim=1)

    @property
    def max_actions(self) -> int:
        return int(self.n_actions.max()) if self.x.shape[0] else 0

    def to(self, device) -> "GraphBatch":
        return GraphBatch(self.x.to(device), self.edge_type.to(device), self.node_kind.to(device),
                          self.mask.to(device), self.texts)

    @classmethod
    def from_graphs(cls, graphs: Sequence, node_features: Sequence) -> "GraphBatch":
        """`node_features[i]`: a NodeFeatures or a (num_nodes, D) tensor in `graphs[i].nodes` order."""
        if len(graphs) != len(node_features):
            raise ValueError(f"got {len(graphs)} graphs but {len(node_features)} node features")
        if not graphs:
            raise ValueError("GraphBatch.from_graphs needs at least one graph")
        feats = [f.stacked() if hasattr(f, "stacked") else torch.as_tensor(f) for f in node_features]
        for g, f in zip(graphs, feats):
            if f.ndim != 2 or f.shape[0] != g.num_nodes:
                raise ValueError(f"node features of shape {tuple(f.shape)} do not match the graph's "
                                 f"{g.num_nodes} nodes ({g.text!r}); encode the same graph")
        dims = {f.shape[1] for f in feats}
        if len(dims) != 1:
            raise ValueError(f"node features have different widths {sorted(dims)}")
        b, n, d = len(graphs), max(f.shape[0] for f in feats), dims.pop()
        x = torch.zeros(b, n, d, dtype=torch.float32)
        edge_type = torch.full((b, n, n), -1, dtype=torch.long)
        node_kind = torch.full((b, n), KIND_PAD, dtype=torch.long)
        for i, (g, f) in enumerate(zip(graphs, feats)):
            m = f.shape[0]
            x[i, :m] = f.float()
            node_kind[i, :m] = torch.tensor(g.node_kinds, dtype=torch.long)
            for e in g.edges:
                t = EDGE_INDEX[e.type]
                edge_type[i, e.src, e.dst] = t
                edge_type[i, e.dst, e.src] = t
        from .words import node_texts
        return cls(x=x, edge_type=edge_type, node_kind=node_kind, mask=node_kind >= 0,
                   texts=[node_texts(g) for g in graphs])


class GAT(nn.Module):
    """One relation-aware graph attention layer with a skip connection (Eq. 6-9)."""

    def __init__(self, in_dim: int, out_dim: int, n_edge_types: int = len(EDGE_TYPES),
                 dropout: float = 0.1, negative_slope: float = 0.2,
                 relation_weight: float = RELATION_WEIGHT, skip: bool = True, vocabulary: Sequence[str] = (),
                 word_drop: float = 0.0, verb_drop: float = 0.0):
        super().__init__()
        self.in_dim, self.out_dim, self.n_edge_types = in_dim, out_dim, n_edge_types
        self.relation_weight = relation_weight
        self.negative_slope = negative_slope
        # Per node kind, the frozen features' mean and std over the training captions (set by the
        # diffusion stage): un-centred MiniLM vectors share one large direction, and training
        # amplified it until every prompt gave the same motion node (MODEL_DIAGNOSIS.md, cause 2).
        self.register_buffer("in_mean", torch.zeros(3, in_dim))
        self.register_buffer("in_scale", torch.ones(3, in_dim))
        self.W = nn.Linear(in_dim, out_dim, bias=False)
        # Attention vectors split in their source and neighbour halves: M^T[a||b] = M_src.a + M_dst.b
        self.M = nn.Parameter(torch.empty(2, out_dim))
        self.M_rel = nn.Parameter(torch.empty(n_edge_types, 2, out_dim))
        self.dropout = nn.Dropout(dropout)
        if not skip:
            self.skip = None
        elif in_dim == out_dim:
            self.skip = nn.Identity()
        else:
            self.skip = nn.Linear(in_dim, out_dim, bias=False)
        self.reset_parameters()
        # Learned word embeddings added to every node's output (core.models.words): None = off.
        from .words import WordBag
        self.words = WordBag(vocabulary, out_dim, word_drop=word_drop, verb_drop=verb_drop) if vocabulary else None

    def reset_parameters(self) -> None:
        nn.init.xavier_uniform_(self.W.weight)
        nn.init.xavier_uniform_(self.M)
        nn.init.xavier_uniform_(self.M_rel.view(self.n_edge_types, -1))
        if isinstance(self.skip, nn.Linear):
            nn.init.xavier_uniform_(self.skip.weight)

    @torch.no_grad()
    def set_input_statistics(self, features: Sequence[torch.Tensor], kinds: Sequence[Sequence[int]]) -> None:
        """Mean and std per node kind of training node features ((num_nodes, D) each, kinds per node)."""
        x, k = torch.cat([f.float() for f in features]), torch.cat([torch.as_tensor(list(c)) for c in kinds])
        for kind in range(3):
            sel = x[k == kind]
            if len(sel) >= 2:
                self.in_mean[kind] = sel.mean(0)
                self.in_scale[kind] = sel.std(0).clamp_min(1e-4)

    def normalised_input(self, batch: GraphBatch) -> torch.Tensor:
        kind = batch.node_kind.clamp(min=0)
        return (batch.x - self.in_mean[kind]) / self.in_scale[kind] * batch.mask[..., None]

    def scores(self, batch: GraphBatch, x: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(Wh (B,N,D'), raw scores e (B,N,N) with -inf off the neighbourhood, neighbourhood mask)."""
        wh = self.W(self.normalised_input(batch) if x is None else x)
        shared = (wh @ self.M[0])[:, :, None] + (wh @ self.M[1])[:, None, :]
        et = batch.edge_type
        has_edge = et >= 0
        # M_r^T [Wh_i || Wh_j] for every type r, then the edge type's one-hot picks one: a gather
        # over (B, N, R) scores instead of a (B, N, N, D') tensor.
        p_src = wh @ self.M_rel[:, 0].T            # (B, N, R)
        p_dst = wh @ self.M_rel[:, 1].T            # (B, N, R)
        r = et.clamp(min=0)
        n = et.shape[1]
        rel = (torch.gather(p_src[:, :, None, :].expand(-1, -1, n, -1), 3, r[..., None])
               + torch.gather(p_dst[:, None, :, :].expand(-1, n, -1, -1), 3, r[..., None]))[..., 0]
        rel = torch.where(has_edge, rel, torch.zeros_like(rel))
        e = F.leaky_relu(shared + self.relation_weight * rel, self.negative_slope)
        eye = torch.eye(et.shape[1], dtype=torch.bool, device=et.device)[None]
        neigh = (has_edge | eye) & batch.mask[:, :, None] & batch.mask[:, None, :]
        return wh, e.masked_fill(~neigh, float("-inf")), neigh

    def attention(self, batch: GraphBatch) -> torch.Tensor:
        """(B, N, N) attention a_ij, rows sum to 1 over each real node's neighbours, 0 elsewhere."""
        _, e, neigh = self.scores(batch)
        return self._softmax(e, neigh)

    @staticmethod
    def _softmax(e: torch.Tensor, neigh: torch.Tensor) -> torch.Tensor:
        # Padded rows have no neighbour at all; give them zeros instead of NaN.
        e = torch.where(neigh.any(-1, keepdim=True), e, torch.zeros_like(e))
        return torch.softmax(e, dim=-1) * neigh

    def forward(self, batch: GraphBatch) -> torch.Tensor:
        x = self.normalised_input(batch)
        wh, e, neigh = self.scores(batch, x)
        alpha = self.dropout(self._softmax(e, neigh))
        out = F.elu(alpha @ wh)
        if self.skip is not None:
            out = out + self.skip(x)
        if self.words is not None:
            if batch.texts is None:
                raise ValueError("this GAT reads node words: build the GraphBatch with GraphBatch.from_graphs")
            ids = self.words.ids(batch.texts, x.shape[1]).to(x.device)
            out = out + self.words(ids, batch.node_kind == KIND_ACTION)
        return out * batch.mask[..., None]

    def guiding_weights(self, batch: GraphBatch) -> torch.Tensor:
        """(B, Kmax) ẽ_k: attention of the motion node on action k (actions are nodes 1..K); 0 on padding."""
        kmax = batch.max_actions
        alpha = self.attention(batch)
        w = alpha[:, 0, 1:1 + kmax]
        is_action = batch.node_kind[:, 1:1 + kmax] == KIND_ACTION
        return w * is_action
