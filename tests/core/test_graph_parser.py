"""Semantic graph parser on real descriptions: actions, roles, phrasal verbs, order, edges."""
from __future__ import annotations

import json

import pytest

from core.graph import EDGE_TYPES, SemanticGraph, parse, parse_many

PAPER = ("a man walks forward, then squats to pick something up with both hands, "
         "stands back up, and resumes walking")


def roles(action) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for s in action.specifics:
        out.setdefault(s.role, []).append(s.text)
    return out


def test_edge_types_are_graphmotions_twelve():
    assert EDGE_TYPES == ["ARG0", "ARG1", "ARG2", "ARG3", "ARG4", "ARGM-LOC", "ARGM-MNR",
                          "ARGM-TMP", "ARGM-DIR", "ARGM-ADV", "MA", "OTHERS"]


def test_paper_example():
    g = parse(PAPER)
    assert [a.verb for a in g.actions] == ["walk", "squat", "pick up", "stand up", "walk"]
    assert [a.local_description for a in g.actions] == [
        "a person walks forward", "a person squats", "a person picks something up with both hands",
        "a person stands back up", "a person walks"]
    walk, _, pick, stand, _ = g.actions
    assert roles(walk)["ARGM-DIR"] == ["forward"]
    assert roles(walk)["ARG0"] == ["a man"]
    assert roles(pick)["ARG1"] == ["something"]
    assert roles(pick)["ARG2"] == ["with both hands"]
    assert roles(stand)["ARGM-DIR"] == ["back"]
    assert [r for _, _, r in g.order] == ["then"] * 4
    # every span points at its own words in the text
    for a in g.actions:
        assert g.text[a.span[0]:a.span[1]].split()[0] == a.text.split()[0]
        for s in a.specifics:
            assert g.text[s.span[0]:s.span[1]] == s.text


@pytest.mark.parametrize("text, verbs", [
    ("a person walk forward", ["walk"]),                       # bare verb form
    ("person jumps", ["jump"]),                                 # no determiner
    ("A human walks four slow steps forward", ["walk"]),        # tagger calls "walks" a noun
    ("someone waves while walking", ["wave", "walk"]),          # "waves" tagged as a noun
    ("a person shrugs shoulders and then kneels down to the ground", ["shrug", "kneel down"]),
    ("the person starts to run in a circle slowly", ["run"]),   # aspectual verb
    ("a person keeps on walking forwards", ["walk"]),
    ("a person turns around and sits down", ["turn around", "sit down"]),
    ("A person stops walking", ["stop"]),
])
def test_actions(text, verbs):
    assert [a.verb for a in parse(text).actions] == verbs


def test_roles_of_a_kick_with_body_part_and_manner():
    g = parse("a man kicks with his left leg slowly twice")
    (kick,) = g.actions
    r = roles(kick)
    assert r["ARG2"] == ["with his left leg"]
    assert r["ARGM-MNR"] == ["slowly"]
    assert r["ARGM-TMP"] == ["twice"]
    assert kick.local_description == "a person kicks with his left leg slowly twice"


@pytest.mark.parametrize("text, role, phrase", [
    ("a person walks in a circle", "ARGM-LOC", "in a circle"),
    ("a person turns on the spot", "ARGM-LOC", "on the spot"),
    ("a person walks counterclockwise", "ARGM-DIR", "counterclockwise"),
    ("a person jumps to the left", "ARGM-DIR", "to the left"),
    ("a person walks in a tired way", "ARGM-MNR", "in a tired way"),
    ("a person waves three times", "ARGM-TMP", "three times"),
    ("a person walks back to the chair", "ARG4", "to the chair"),
    ("a person gets up from the floor", "ARG3", "from the floor"),
    ("a person raises both arms above the head", "ARGM-LOC", "above the head"),
    ("a person raises both arms above the head", "ARG1", "both arms"),
    ("a person walks four steps", "OTHERS", "four steps"),
    ("someone reaches for the ceiling with the right hand", "ARG4", "for the ceiling"),   # a goal
    ("someone reaches for the ceiling with the right hand", "ARG2", "with the right hand"),
    ("a person stretches for a long time", "ARGM-TMP", "for a long time"),                 # a duration
    ("a person dances for a while", "ARGM-TMP", "for a while"),
    ("a girl waves wildly with both arms", "ARGM-MNR", "wildly"),   # the adverb hangs under "with"
    ("a girl waves wildly with both arms", "ARG2", "with both arms"),
    # spaCy reads "to side" as an infinitive; the phrase is the whole idiom
    ("a woman flaps her right hand from side to side", "ARGM-DIR", "from side to side"),
    ("a man sways from side to side", "ARGM-DIR", "from side to side"),
    ("a person walks from one side to the other", "ARGM-DIR", "from one side"),   # two roles, not an idiom
])
def test_role_mapping(text, role, phrase):
    (action,) = parse(text).actions
    assert phrase in roles(action).get(role, []), roles(action)


def test_local_description_keeps_from_side_to_side():
    (wave, bow) = parse("a person waves the right hand from side to side, then bows").actions
    assert wave.local_description == "a person waves the right hand from side to side"
    assert bow.local_description == "a person bows"


def test_local_description_is_regular():
    g = parse("A person is slowly walking backwards")
    assert g.actions[0].local_description == "a person slowly walks backwards"
    g = parse("the woman was pushed to the left")
    assert g.actions[0].local_description == "a person is pushed to the left"
    assert roles(g.actions[0])["ARG1"] == ["the woman"]   # a passive subject is the patient


@pytest.mark.parametrize("text, verbs, rels", [
    ("a person jumps after walking forward", ["walk", "jump"], ["then"]),
    ("before jumping, a person claps", ["clap", "jump"], ["then"]),
    ("a person waves while walking", ["wave", "walk"], ["while"]),
    ("a person walks forward, slowly turning to the left", ["walk", "turn"], ["while"]),
    # a finite progressive in a list (parsed as an advcl) is the next action, not a participle
    ("a man is waving his left arm in a manly way, is raising the left hand briskly, and then bows",
     ["wave", "raise", "bow"], ["then", "then"]),
    ("a person jumps, turns and then sits down", ["jump", "turn", "sit down"], ["then", "then"]),
    ("a person jumps to the left, then to the right", ["jump", "jump"], ["then"]),
])
def test_temporal_order(text, verbs, rels):
    g = parse(text)
    assert [a.verb for a in g.actions] == verbs
    assert [r for _, _, r in g.order] == rels
    assert [(a, b) for a, b, _ in g.order] == [(i, i + 1) for i in range(len(verbs) - 1)]


def test_after_reverses_and_keeps_roles():
    g = parse("a person jumps after walking forward")
    assert g.actions[0].local_description == "a person walks forward"
    assert g.actions[1].local_description == "a person jumps"


def test_no_movement_verb_gives_motion_node_only():
    g = parse("the sky is blue")
    assert g.actions == [] and g.specifics == [] and g.edges == []
    assert g.num_nodes == 1 and g.nodes[0].text == "the sky is blue" and g.nodes[0].span == (0, 15)


def test_nodes_and_edges_are_consistent():
    g = parse("a person walks forward and waves with the right hand")
    k, s = len(g.actions), len(g.specifics)
    assert g.num_nodes == len(g.nodes) == 1 + k + s
    assert g.node_kinds == [0] + [1] * k + [2] * s
    ma = [e for e in g.edges if e.type == "MA"]
    assert [(e.src, e.dst) for e in ma] == [(0, 1 + i) for i in range(k)]
    others = [e for e in g.edges if e.type != "MA"]
    assert len(others) == s
    for e in others:
        assert 1 <= e.src <= k and e.dst > k
        assert g.nodes[e.dst].role == e.type
    assert all(e.type in EDGE_TYPES for e in g.edges)


def test_json_round_trip():
    g = parse(PAPER)
    d = json.loads(json.dumps(g.to_dict()))
    back = SemanticGraph.from_dict(d)
    assert back.to_dict() == g.to_dict()
    assert [e.to_dict() for e in back.edges] == d["edges"]


def test_parse_many_matches_parse_and_is_deterministic():
    texts = [PAPER, "person jumps", "the sky is blue", "a person waves while walking"]
    many = parse_many(texts)
    assert [g.to_dict() for g in many] == [parse(t).to_dict() for t in texts]
    assert [g.to_dict() for g in parse_many(texts)] == [g.to_dict() for g in many]


def test_parse_many_names_the_bad_entry():
    with pytest.raises(ValueError, match="description 1: .*type a description of a movement"):
        parse_many(["a person walks", "   "])


@pytest.mark.parametrize("text, verbs", [
    # wordings of core.data.captions (the training captions of the default model)
    ("a figure first sprints to the left side, then waves both hands wearily", ["sprint", "wave"]),
    ("a person walks forward, after that turns left", ["walk", "turn"]),
    ("a figure dances to a rhythm in a feminine way, after that jogs in place", ["dance", "jog"]),
    ("someone waves with the right hand and then makes slashing strikes with the arms", ["wave", "slash"]),
    ("the person beckons someone to come youthfully", ["beckon"]),
    ("a human guides someone with a sweeping arm gesture proudly", ["guide"]),
    ("a person says bye-bye with a wave of the hand", ["say"]),
    ("first a person bows, then walks forward, and finally sits down", ["bow", "walk", "sit down"]),
    # "then <adverb> <verb>": the tagger calls the verb a noun and the "-ly" word an adjective
    ("the woman wiggles her left hand with a cocky swagger, then actively saunters backwards to the right",
     ["wiggle", "saunter"]),
    ("a figure first wiggles their right arm in the air in a musical, showy way, then childishly wanders to the left",
     ["wiggle", "wander"]),
    ("a guy wanders diagonally forward to the right like a tough man and then childishly races straight ahead",
     ["wander", "race"]),
])
def test_training_caption_wordings(text, verbs):
    g = parse(text)
    assert [a.verb for a in g.actions] == verbs
    assert all(r == "then" for _, _, r in g.order)


def test_manner_phrases_stay_with_their_action():
    g = parse("a person walks forward in a tired way, then waves their left hand happily")
    walk, wave = g.actions
    assert roles(walk)["ARGM-MNR"] == ["in a tired way"]
    assert roles(wave)["ARGM-MNR"] == ["happily"]
    assert wave.local_description == "a person waves their left hand happily"


def test_posture_participle_is_a_manner_not_an_action():
    g = parse("A person stands with both arms stretched out")
    (stand,) = g.actions
    assert stand.verb == "stand"
    assert roles(stand)["ARGM-MNR"] == ["with both arms stretched out"]


@pytest.mark.parametrize("text, verbs", [
    # human wordings of the Bandai contents: the user's verb is kept (it names the slider)
    ("a man strolls straight ahead", ["stroll"]),
    ("a woman saunters forward", ["saunter"]),
    ("a man treads slowly forward", ["tread"]),
    ("a person trots forward", ["trot"]),
    ("someone dashes forward", ["dash"]),
    ("a person takes a bow", ["bow"]),
    ("the human takes a deep bow", ["bow"]),
    ("a person bends forward at the waist", ["bend"]),
    ("someone shoots his right arm up", ["shoot up"]),
    ("a person puts up both hands", ["put up"]),
    ("a person sticks her left hand up", ["stick up"]),
    ("a person reaches up with the left hand", ["reach up"]),
    ("the person lifts his right arm above his head", ["lift"]),
    ("a person veers left", ["veer"]),
    ("a person curves to the right", ["curve"]),
    # purposes and manners are not actions of their own
    ("a man waves a hand to say goodbye", ["wave"]),
    ("a man waves both hands to say hello", ["wave"]),
    ("a man waves his right hand in greeting", ["wave"]),
    ("a person walks diagonally backward to the left as if exhausted", ["walk"]),
    ("a human dances as though worn out", ["dance"]),
    ("a character first wanders straight forward stiffly like an old person, then pivots to the right",
     ["wander", "pivot"]),
    # verbs the tagger hung on the previous clause
    ("a person first ambles forward at an angle to the left sluggishly, then shuffles to the left", ["amble", "shuffle"]),
    ("a human strolls sideways to his left like a giant, after that lifts both of his arms above his head",
     ["stroll", "lift"]),
    ("a person raises both hands happily, kicks theatrically, like in a musical, and then waves bye-bye",
     ["raise", "kick", "wave"]),
    ("a person calls out to someone, then dances timidly, and waves goodbye proudly", ["call out", "dance", "wave"]),
    ("the subject runs in a straight line in a sad way, then turns to its left", ["run", "turn"]),
    ("a human throws punches proudly", ["throw"]),
    # KIT-ML
    ("A human performs a 90 degree right curve", ["curve"]),
    ("A human slowly walks forwards then stops.", ["walk", "stop"]),
])
def test_human_wordings_of_the_training_contents(text, verbs):
    assert [a.verb for a in parse(text).actions] == verbs
