"""Which training items a stage draws how often: content classes of the Bandai build's item names,
class-balanced weights (the diffusion stage) and boosted classes or action families (a VAE stage
that must learn a rare detail, e.g. the waves' swing or the CMU kicks)."""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np


def _name_parts(name: str) -> tuple[bool, list[str]]:
    """(mirrored, the "_"-separated fields) of a single clip's item name, e.g.
    "Mdataset-2_wave-left-hand_feminine_008" -> (True, [dataset-2, wave-left-hand, feminine, 008])."""
    mirrored = name.startswith("M")
    return mirrored, (name[1:] if mirrored else name).split("_")


def content_class(name: str) -> str:
    """Sampling class of a dataset item: the Bandai content label (mirrored copies, "M..." names,
    take the mirrored label), "composition" for the builder's multi-action sequences, else the name."""
    from ..data.captions import mirror_label

    if name.startswith("comp_"):
        return "composition"
    mirrored, parts = _name_parts(name)
    if parts[0] == "cmu" and len(parts) >= 3:
        # a CMU item (core.data.cmu: cmu_<subject>_<trial>_<tag>) has no content label; its subject
        # stands for one (a subject's trials share a theme: 13 boxes, 79 mimes, 105 jumps and
        # steps), so the ~110 subjects are balanced against each other and the Bandai classes
        return f"cmu-{parts[1]}"
    if len(parts) < 3:
        return name
    return mirror_label(parts[1]) if mirrored else parts[1]


def sampling_weights(names: Sequence[str], power: float, comp_share: float = 0.0) -> np.ndarray:
    """Per-item probabilities: compositions keep their natural share (or `comp_share` > 0 of the
    draws, so more compositions in a build need not take rows from the single clips); single clips
    of class c get weight n_c^-power among themselves (power 0.5: bow, 15 source clips, goes from
    0.3 % to ~2 %)."""
    if not 0.0 <= comp_share < 1.0:
        raise ValueError(f"comp_share must be in [0, 1), got {comp_share}")
    classes = [content_class(n) for n in names]
    counts: dict[str, int] = {}
    for c in classes:
        counts[c] = counts.get(c, 0) + 1
    is_comp = np.array([c == "composition" for c in classes])
    w = np.array([counts[c] ** -power for c in classes], dtype=np.float64)
    p = np.zeros(len(names))
    if comp_share <= 0 or not is_comp.any() or is_comp.all():
        comp_share = is_comp.mean()
    if is_comp.any():
        p[is_comp] = comp_share / is_comp.sum()
    if (~is_comp).any():
        p[~is_comp] = (1 - comp_share) * w[~is_comp] / w[~is_comp].sum()
    return p / p.sum()


def content_style(name: str) -> str | None:
    """The Bandai style label of a single clip's item name ("feminine" in
    "Mdataset-2_wave-left-hand_feminine_008"), or None for compositions and other names."""
    if name.startswith("comp_"):
        return None
    parts = _name_parts(name)[1]
    return parts[2] if len(parts) >= 4 else None


def _check_factors(factors: Mapping[str, float], what: str) -> None:
    bad = {k: v for k, v in factors.items() if not (float(v) > 0 and np.isfinite(float(v)))}
    if bad:
        raise ValueError(f"{what} factors must be positive numbers, got {bad}")


def boosted_weights(names: Sequence[str], boost: Mapping[str, float],
                    item_factors: Sequence[float] | None = None) -> np.ndarray:
    """Per-item probabilities where an item of content class c weighs boost[c] (others 1), e.g.
    {"wave-both-hands": 3}: each wave clip drawn three times as often as another clip. A key
    "c/style" weighs the clips of class c in that style, on top of c's own factor (the two
    multiply): {"wave-left-hand": 3, "wave-left-hand/feminine": 4} draws the feminine left waves
    12 times as often. A key that no item has is a typo, not a no-op. `item_factors` (one per
    item, e.g. `action_factors`) multiply in."""
    classes = [content_class(n) for n in names]
    styled = [f"{c}/{s}" for c, s in zip(classes, (content_style(n) for n in names))]
    present = set(classes) | set(styled)
    missing = sorted(set(boost) - present)
    if missing:
        raise ValueError(f"boost names content class(es) {missing} that no training item has; "
                         f"the classes are {sorted(set(classes))}, each may take a style as "
                         f"'class/style', e.g. {sorted(set(styled) - set(classes))[:3]}")
    _check_factors(boost, "boost")
    w = np.array([float(boost.get(c, 1.0)) * float(boost.get(cs, 1.0)) for c, cs in zip(classes, styled)],
                 dtype=np.float64)
    if item_factors is not None:
        f = np.asarray(item_factors, dtype=np.float64)
        if f.shape != w.shape:
            raise ValueError(f"item_factors has {f.size} values for {w.size} items")
        w = w * f
    return w / w.sum()


def check_boosts(boost, boost_actions, what: str) -> None:
    """A recipe's `boost` must map content classes and `boost_actions` known action families to
    numbers (their signs, and whether an item has them, are checked where they are used)."""
    from ..data.action_families import CMU_FAMILIES

    if not isinstance(boost, dict) or not all(isinstance(k, str) and isinstance(v, (int, float))
                                              for k, v in boost.items()):
        raise ValueError(f'{what}: boost must map content classes to factors, e.g. {{"wave-both-hands": 3}}, '
                         f"got {boost!r}")
    if not isinstance(boost_actions, dict) or not all(
            k in CMU_FAMILIES and isinstance(v, (int, float)) for k, v in boost_actions.items()):
        raise ValueError(f"{what}: boost_actions must map action families ({', '.join(CMU_FAMILIES)}) "
                         f'to factors, e.g. {{"kick": 6}}, got {boost_actions!r}')


def action_factors(item_families: Sequence[Sequence[str]], boost_actions: Mapping[str, float]) -> np.ndarray:
    """Per-item factors for a {family: factor} boost (e.g. {"kick": 6}): an item whose descriptions
    name families F weighs max(boost_actions[f] for f in F), others 1. The largest, not the product:
    a "jumps and kicks" item is not drawn 36 times as often. A family no item names is a typo."""
    _check_factors(boost_actions, "boost_actions")
    named = {f for fams in item_families for f in fams}
    missing = sorted(set(boost_actions) - named)
    if missing:
        raise ValueError(f"boost_actions names action families {missing} that no training item's descriptions "
                         f"name; these do: {sorted(named)}")
    return np.array([max([float(boost_actions[f]) for f in fams if f in boost_actions], default=1.0)
                     for fams in item_families], dtype=np.float64)


def weighted_order(p: np.ndarray, seed: int, epoch: int) -> list[int]:
    """One epoch of a weighted stage: len(p) item indices drawn with replacement by `p`, the same
    for a given seed and epoch on every rank."""
    return np.random.default_rng([seed, epoch]).choice(len(p), size=len(p), p=p).tolist()


def rank_batches(order: Sequence[int], batch_size: int, rank: int, world: int) -> list[list[int]]:
    """This rank's share of each global batch of `order` (batch_size items per rank); a global
    batch too short to give every rank an item gives its first one to the ranks left without."""
    g = batch_size * world
    chunks = [list(order[i: i + g]) for i in range(0, len(order), g)]
    return [c[rank::world] or c[:1] for c in chunks]
