"""A trainable bag of words beside the frozen text encoder.

MiniLM puts "raises the right hand" and "... left hand" at cosine 0.98: the words that decide the
motion (left / right / both / arm / bow ...) barely move the sentence vector. Each graph node also
gets the mean of learned embeddings of its own words (motion node: the whole sentence; action:
its verb; specific: its phrase), added to the GAT output. The vocabulary is the training captions'
words (counted once, stored in the model's config); words outside it add nothing, so the frozen
features still carry unseen wording.

`word_drop` (training only) turns each known word into an unknown one with that probability: a
prompt with an unseen verb or adverb gives its node an empty bag, and without the drop the model
never met an empty bag on a node that has words, so it fell back on whatever the other words
implied (the left arm for "hoists his right arm").

`verb_drop` (training only) makes an action's verb unknown everywhere at once, with that
probability per action: in its action node and in every other node of the graph (the motion
node's bag holds the whole sentence). An unseen verb ("flaps", "saunters") is missing from both;
independent word drops of 0.15 left a verb out of both for about 2 % of the verbs only.
"""
from __future__ import annotations

import re
from collections import Counter
from typing import Iterable, Sequence

import torch
from torch import nn

# Words that name nobody's motion: subjects, articles, pronouns, fillers.
STOPWORDS = frozenset("""
a an the and then after before as of to in on at with by from for into onto up down over
person someone somebody man woman human character figure people guy girl boy he she they it his her
their its them him this that is are was be being been who which while also again same way
""".split())
_WORD = re.compile(r"[a-z]+")


def normalise(word: str) -> str:
    """Lower-case, plural -> singular for the body-part and count words that matter here."""
    w = word.lower()
    if len(w) > 3 and w.endswith("s") and not w.endswith(("ss", "us", "is")):
        w = w[:-1]
    return w


def words_of(text: str) -> list[str]:
    return [normalise(w) for w in _WORD.findall(text.lower()) if w not in STOPWORDS and len(w) > 1]


def build_vocabulary(texts: Iterable[str], min_count: int = 3, max_size: int = 2000) -> list[str]:
    """The most frequent content words of `texts` (count >= min_count), sorted by count then name."""
    counts = Counter(w for t in texts for w in set(words_of(t)))
    kept = sorted((w for w, c in counts.items() if c >= min_count), key=lambda w: (-counts[w], w))
    return kept[:max_size]


def node_texts(graph) -> list[str]:
    """The words each node of `graph` stands for, in `graph.nodes` order."""
    return [graph.text] + [a.text for a in graph.actions] + [s.text for s in graph.specifics]


class WordBag(nn.Module):
    """Mean of learned word embeddings per node: (B, N, dim); zero for nodes without known words."""

    def __init__(self, vocabulary: Sequence[str], dim: int, max_words: int = 24, word_drop: float = 0.0,
                 verb_drop: float = 0.0):
        super().__init__()
        for name, p in (("word_drop", word_drop), ("verb_drop", verb_drop)):
            if not 0.0 <= p < 1.0:
                raise ValueError(f"{name} must be in [0, 1), got {p}")
        self.word_drop = float(word_drop)
        self.verb_drop = float(verb_drop)
        self.vocabulary = list(vocabulary)
        self.index = {w: i + 1 for i, w in enumerate(self.vocabulary)}   # 0 = padding / unknown
        self.max_words = max_words
        self.emb = nn.Embedding(len(self.vocabulary) + 1, dim, padding_idx=0)
        nn.init.normal_(self.emb.weight, std=0.02)
        with torch.no_grad():
            self.emb.weight[0].zero_()

    def ids(self, texts_per_graph: Sequence[Sequence[str]], n_nodes: int) -> torch.Tensor:
        """(B, n_nodes, max_words) long word ids of every node's text (0 = none)."""
        out = torch.zeros(len(texts_per_graph), n_nodes, self.max_words, dtype=torch.long)
        for b, texts in enumerate(texts_per_graph):
            for n, t in enumerate(texts[:n_nodes]):
                ids = [self.index[w] for w in words_of(t) if w in self.index][: self.max_words]
                if ids:
                    out[b, n, : len(ids)] = torch.tensor(ids)
        return out

    def forward(self, ids: torch.Tensor, is_action: torch.Tensor | None = None) -> torch.Tensor:
        """`ids` (B, N, W) from `ids()`; `is_action` (B, N) bool marks the action nodes (for verb_drop)."""
        if self.training and self.verb_drop > 0 and is_action is not None:
            ids = drop_verbs(ids, is_action, self.verb_drop)
        if self.training and self.word_drop > 0:
            # torch's global generator: the trainer seeds it per batch, as for the other dropouts
            keep = torch.rand(ids.shape, device=ids.device) >= self.word_drop
            ids = ids * keep
        e = self.emb(ids)                                   # (B, N, W, dim), padding rows are zero
        n = (ids > 0).sum(-1, keepdim=True).clamp_min(1).to(e.dtype)
        return e.sum(-2) / n


def drop_verbs(ids: torch.Tensor, is_action: torch.Tensor, p: float) -> torch.Tensor:
    """With probability p per action node, its words become unknown in every node of its graph."""
    dropped = (torch.rand(is_action.shape, device=ids.device) < p) & is_action          # (B, N)
    gone = torch.where(dropped[..., None], ids, torch.zeros_like(ids)).flatten(1)       # (B, N*W)
    hit = (ids[..., None] == gone[:, None, None, :]).any(-1) & (ids > 0)                # (B, N, W)
    return ids.masked_fill(hit, 0)
