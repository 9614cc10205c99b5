"""TextEncoder: frozen transformer token states pooled into motion / action / specific node features."""
from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Iterable, Sequence

import torch

from .backends import POOL_EOS, Backend, load_backend
from .pooling import pool_spans


@dataclass
class NodeFeatures:
    """Node features of one graph, in `graph.nodes` order: motion, actions, specifics."""

    motion: torch.Tensor      # (D,)
    actions: torch.Tensor     # (K, D)
    specifics: torch.Tensor   # (S, D)

    def stacked(self) -> torch.Tensor:
        """(1 + K + S, D), rows aligned with `graph.nodes`."""
        return torch.cat([self.motion[None], self.actions, self.specifics], dim=0)


def _graph_key(graph) -> tuple:
    return (
        graph.text,
        tuple(tuple(a.verb_spans or [a.span]) for a in graph.actions),
        tuple(s.span for s in graph.specifics),
    )


class TextEncoder:
    """Frozen text encoder. `name`: "minilm" (default, 384-d), "clip:<dir>" (768-d) or a folder.

    Motion node: mean of all token states (MiniLM, the sentence-transformers pooling), or the
    end-of-text token's state for CLIP (its pooled output, what the paper's [CLS] refers to).
    Action node: mean of its verb words' tokens. Specific node: mean of its phrase's tokens.
    Results are cached by graph (text + spans), least recently used first out.
    """

    def __init__(self, name: str = "minilm", device: str = "cpu", cache_size: int = 4096,
                 batch_size: int = 64):
        self.backend: Backend = load_backend(name, device)
        self.name = name
        self.device = torch.device(device)
        self.batch_size = int(batch_size)
        self.cache_size = int(cache_size)
        self._cache: OrderedDict[tuple, NodeFeatures] = OrderedDict()
        self._lock = threading.Lock()

    @property
    def dim(self) -> int:
        return self.backend.dim

    # -- token states ---------------------------------------------------------------------------
    @torch.inference_mode()
    def _token_states(self, texts: Sequence[str]) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
        """Per text: (states (L, D), offsets (L, 2), sentence vector (D,)), on the CPU, float32."""
        out: list = [None] * len(texts)
        # Sorting by length keeps padding small inside each batch.
        order = sorted(range(len(texts)), key=lambda i: len(texts[i]))
        tok = self.backend.tokenizer
        for b in range(0, len(order), self.batch_size):
            idx = order[b:b + self.batch_size]
            enc = tok([texts[i] for i in idx], padding=True, truncation=True,
                      max_length=self.backend.max_length, return_offsets_mapping=True,
                      return_tensors="pt")
            offsets = enc.pop("offset_mapping")
            enc = {k: v.to(self.device) for k, v in enc.items()}
            res = self.backend.model(**enc)
            states = res.last_hidden_state.float().cpu()
            mask = enc["attention_mask"].cpu().bool()
            if self.backend.pooling == POOL_EOS:
                sentence = res.pooler_output.float().cpu()
            else:
                m = mask[..., None].float()
                sentence = (states * m).sum(1) / m.sum(1).clamp(min=1.0)
            for j, i in enumerate(idx):
                n = int(mask[j].sum())
                out[i] = (states[j, :n], offsets[j, :n], sentence[j])
        return out

    # -- public API -----------------------------------------------------------------------------
    def encode(self, graph) -> NodeFeatures:
        return self.encode_many([graph])[0]

    def encode_many(self, graphs: Iterable, ) -> list[NodeFeatures]:
        """Node features of many graphs, transformer calls batched (training-time precomputation)."""
        graphs = list(graphs)
        keys = [_graph_key(g) for g in graphs]
        result: list[NodeFeatures | None] = [None] * len(graphs)
        missing: dict[tuple, list[int]] = {}
        with self._lock:
            for i, k in enumerate(keys):
                hit = self._cache.get(k)
                if hit is not None:
                    self._cache.move_to_end(k)
                    result[i] = hit
                else:
                    missing.setdefault(k, []).append(i)
        if missing:
            todo = [graphs[ids[0]] for ids in missing.values()]
            states = self._token_states([g.text for g in todo])
            with self._lock:
                for (k, ids), g, st in zip(missing.items(), todo, states):
                    feats = self._pool(g, *st)
                    for i in ids:
                        result[i] = feats
                    self._cache[k] = feats
                    while len(self._cache) > self.cache_size:
                        self._cache.popitem(last=False)
        return result  # type: ignore[return-value]

    def _pool(self, graph, states, offsets, sentence) -> NodeFeatures:
        d = self.dim
        actions = [pool_spans(states, offsets, a.verb_spans or [a.span], sentence) for a in graph.actions]
        specifics = [pool_spans(states, offsets, [s.span], sentence) for s in graph.specifics]
        return NodeFeatures(
            motion=sentence.clone(),
            actions=torch.stack(actions) if actions else torch.zeros(0, d),
            specifics=torch.stack(specifics) if specifics else torch.zeros(0, d),
        )

    def encode_sentences(self, texts: Sequence[str]) -> torch.Tensor:
        """(B, D) pooled sentence vectors, L2-normalised (search, retrieval, the evaluator)."""
        if isinstance(texts, str):
            texts = [texts]
        texts = list(texts)
        if not texts:
            return torch.zeros(0, self.dim)
        vecs = torch.stack([s for _, _, s in self._token_states(texts)])
        return torch.nn.functional.normalize(vecs, dim=-1)

    def clear_cache(self) -> None:
        with self._lock:
            self._cache.clear()
