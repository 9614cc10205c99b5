"""Drawing the compositions of one split: which clips, how many, how long."""
from __future__ import annotations

import numpy as np

from .captions import LOCOMOTION, make_captions
from .compose import Piece, compose, crop_piece
from .convert import Item, finish_actions, item_rng


def content_groups(pool: list[Item]) -> list[list[Item]]:
    """The pool's clips per content label, labels in sorted order (for `draw_pieces(groups=)`)."""
    groups: dict[str, list[Item]] = {}
    for it in pool:
        groups.setdefault(it.content, []).append(it)
    return [groups[c] for c in sorted(groups)]


def draw_pieces(pool: list[Item], k: int, max_frames: int, overlap: int, rng: np.random.Generator,
                groups: list[list[Item]] | None = None) -> list[Piece] | None:
    """k clips in a row (no content twice in a row), locomotion cropped so the whole fits in max_frames.
    Without `groups` every clip is equally likely (a label with 1 % of the clips, such as bow, ends up
    in 0.6 % of the compositions); with `groups` (`content_groups(pool)`) a content label is drawn
    first, uniformly, then one of its clips.

    None when the draw does not fit (the caller draws again).
    """
    picks: list[Item] = []
    for _ in range(8 * k):
        if groups:
            members = groups[int(rng.integers(len(groups)))]
            it = members[int(rng.integers(len(members)))]
        else:
            it = pool[int(rng.integers(len(pool)))]
        if picks and it.content == picks[-1].content:
            continue
        picks.append(it)
        if len(picks) == k:
            break
    if len(picks) < k:
        return None
    pieces = [Piece(it.name, it.joints, it.content, it.style) for it in picks]
    budget = max_frames + 1 + overlap * (k - 1)  # +1: the features drop a frame
    fixed = sum(len(p.joints) for p in pieces if p.content not in LOCOMOTION)
    loco = [i for i, p in enumerate(pieces) if p.content in LOCOMOTION]
    if fixed + 30 * len(loco) > budget:
        return None  # the gestures alone do not fit
    if loco:
        # each locomotion piece gets a random share of what the gestures leave
        share = rng.dirichlet(np.ones(len(loco))) * (budget - fixed - 30 * len(loco)) + 30
        for i, s in zip(loco, share):
            pieces[i] = crop_piece(pieces[i], int(s), rng)
    if sum(len(p.joints) for p in pieces) - overlap * (k - 1) > max_frames + 1:
        return None
    return pieces


def build_compositions(items: list[Item], n: int, settings, split_name: str) -> list[tuple[Item, np.ndarray]]:
    """`n` compositions from the clips of one split (never mixing splits), with joints to write."""
    pool = [it for it in items if it.joints is not None]
    if n <= 0 or len({it.content for it in pool}) < 2:
        return []
    groups = content_groups(pool) if settings.comp_by_content else None
    out = []
    for i in range(n):
        name = f"comp_{split_name}_{i:05d}"
        rng = item_rng(settings.seed, name)
        made = None
        for _ in range(20):
            k = int(rng.integers(settings.comp_min_actions, settings.comp_max_actions + 1))
            # target length: locomotion is cropped to fill it; gestures-only draws may stay shorter
            target = int(rng.integers(settings.comp_min_frames, settings.max_frames + 1))
            pieces = draw_pieces(pool, k, target, settings.overlap, rng, groups)
            if not pieces:
                continue
            joints, actions = compose(pieces, settings.overlap)
            # a walk that turns is two actions: keep the action count, not the clip count, in range;
            # short clips get shorter fades, so the joined length is checked here, not guessed
            if len(actions) <= settings.comp_max_actions and len(joints) - 1 <= settings.max_frames:
                made = joints, actions
                break
        if made is None:
            continue
        joints, actions = made
        captions = make_captions(actions, rng, settings.captions_per_clip)
        item = Item(
            name=name,
            recording="+".join(p.name for p in pieces),
            content="+".join(p.content for p in pieces),
            style="+".join(p.style for p in pieces),
            frames=len(joints) - 1,
            captions=captions,
            actions=finish_actions(actions, len(joints) - 1),
            kind="composition",
        )
        out.append((item, joints))
    return out
