"""The shipped model at the default sliders on a three-action prompt: every action gets its own
range of at least 1 s and the guidance puts the action there. With the GAT's shares alone (walk
0.17, wave 0.17, bow 0.67) seed 0 stood through its walk: frames 0-6 of 196, 1 cm of travel
(docs/GUIDANCE.md, "Default λ and each action's second")."""
import numpy as np

from core.eval.probes import measure

PROMPT = "a man walks forward, then waves with his right hand, and then bows"


def test_each_action_of_walk_wave_bow_gets_a_second_and_shows(default_pipe):
    parsed = default_pipe.parse(PROMPT)
    assert [a.verb for a in parsed.graph.actions] == ["walk", "wave", "bow"]
    assert min(parsed.lambdas) >= 0.5, parsed.lambdas
    for seed in (0, 1):
        r = default_pipe.generate(PROMPT, seed=seed)
        (w0, w1), (v0, v1), (b0, b1) = r.action_ranges
        walk, wave, bow = measure(r.joints[w0:w1]), measure(r.joints[v0:v1]), measure(r.joints[b0:b1])
        print(f"seed {seed}: ranges {r.action_ranges}, walk {walk.travel:.2f} m, wave {wave.reversals['right']} "
              f"reversals, bow {100 * bow.head_drop:.0f} cm")
        assert min(e - s for s, e in r.action_ranges) >= 20, r.action_ranges
        # measured 1.49 / 1.66 m (seeds 0 / 1), 10 / 11 reversals, 19 / 27 cm
        assert walk.travel >= 1.0 and wave.reversals["right"] >= 4 and bow.head_drop >= 0.10
        assert np.array_equal(default_pipe.generate(PROMPT, seed=seed).joints, r.joints)
