"""The shipped model's predicted length on a turn: the data captions its walk-turn clips "a person
walks forward, then turns left" (two actions, ~106 frames). Summing a walk and a turn (196 frames)
decoded the clip's turning rate over twice its time: every seed spun 181-280 degrees. With the
verb sequence's own length (LengthConfig.per_sequence) the take turns a quarter turn or a little
more (docs/GENERATION.md, "Length")."""
import numpy as np

from core.eval.probes import measure

PROMPT = "someone walks forward, then turns left"


def test_walk_then_turn_turns_and_does_not_spin(default_pipe):
    rule = default_pipe.cfg.length
    assert rule.per_sequence.get("walk>turn"), "the shipped config.json should hold per_sequence (python -m core.train length)"
    turns = []
    for seed in (0, 1, 2):
        r = default_pipe.generate(PROMPT, seed=seed)
        assert len(r.joints) == round(rule.per_sequence["walk>turn"])
        turns.append(measure(r.joints).turn_deg)
        walk, turn = r.action_ranges
        assert np.linalg.norm(r.joints[walk[1] - 1, 0, [0, 2]] - r.joints[0, 0, [0, 2]]) >= 1.0  # it walks first
    print("heading change (+ = left):", np.round(turns))
    assert all(45 <= t <= 175 for t in turns), turns
