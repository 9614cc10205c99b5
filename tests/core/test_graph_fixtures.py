"""Parser accuracy on 50 hand-checked KIT-ML descriptions (tests/fixtures/graph/)."""
from __future__ import annotations

from pathlib import Path

import pytest

from core.graph import EDGE_TYPES
from core.graph.accuracy import load_fixtures, score

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "graph" / "kitml_hand_checked.json"


@pytest.fixture(scope="module")
def result():
    return score(load_fixtures(FIXTURES))


def test_fixture_file_is_well_formed():
    items = load_fixtures(FIXTURES)
    assert len(items) == 50
    assert len({f["text"] for f in items}) == 50
    for f in items:
        assert f["text"].strip()
        assert len(f["order"]) == max(0, len(f["actions"]) - 1)
        for a in f["actions"]:
            assert a["verb"]
            for role, phrase in a["roles"]:
                assert role in EDGE_TYPES and role not in ("MA", "ARG0")
                assert phrase.lower() in f["text"].lower(), (f["text"], phrase)


def test_fixture_sentences_are_real_kitml(shared_data):
    import json

    kit = json.loads((shared_data / "kitml-texts" / "train_sentences.json").read_text())
    texts = {t for v in kit.values() for t in v["texts"]}
    assert all(f["text"] in texts for f in load_fixtures(FIXTURES))


def test_action_accuracy(result):
    # measured 0.92 (46 / 50 sentences with exactly the annotated verbs, in order)
    assert result["action_sequence_accuracy"] >= 0.88, result["misses"]
    assert result["action_recall"] >= 0.9 and result["action_precision"] >= 0.9


def test_role_accuracy(result):
    # measured F1 0.89 (precision 0.91, recall 0.87) over roles other than the subject
    assert result["role_f1"] >= 0.85, result["misses"]


def test_order_accuracy(result):
    assert result["order_sentences"] >= 15
    assert result["order_accuracy"] >= 0.85, result["misses"]


def test_scorer_detects_a_wrong_annotation():
    items = load_fixtures(FIXTURES)[:5]
    wrong = [dict(f, actions=[dict(a, verb=a["verb"] + "x") for a in f["actions"]]) for f in items]
    assert score(wrong)["action_sequence_accuracy"] == 0.0
    assert score(items)["action_sequence_accuracy"] > 0.0
