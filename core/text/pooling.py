"""Pools token states over character spans through the tokenizer's offset mapping."""
from __future__ import annotations

import torch


def tokens_in_span(offsets: torch.Tensor, span: tuple[int, int]) -> torch.Tensor:
    """Bool mask (L,) of the tokens whose characters overlap `span`; special tokens never match."""
    start, end = span
    tok_start, tok_end = offsets[:, 0], offsets[:, 1]
    real = tok_end > tok_start   # special and padding tokens have an empty (0, 0) offset
    return real & (tok_start < end) & (tok_end > start)


def pool_spans(states: torch.Tensor, offsets: torch.Tensor, spans: list[tuple[int, int]],
               fallback: torch.Tensor) -> torch.Tensor:
    """Mean of the token states covering the union of `spans`; `fallback` when none survives
    (e.g. the span lies past the tokenizer's maximum length)."""
    mask = torch.zeros(states.shape[0], dtype=torch.bool)
    for span in spans:
        mask |= tokens_in_span(offsets, span)
    if not bool(mask.any()):
        return fallback.clone()
    return states[mask].mean(dim=0)
