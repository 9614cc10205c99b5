"""Bad input to the parser: a graph or a clear ValueError, never a crash."""
from __future__ import annotations

import pytest

from core.graph import MAX_WORDS, parse


@pytest.mark.parametrize("text", ["", "   ", "\n\t ", "😀🕺", "!!! ???", "<p></p>", "1234"])
def test_nothing_to_describe_raises_a_clear_error(text):
    with pytest.raises(ValueError, match="type a description of a movement"):
        parse(text)


@pytest.mark.parametrize("bad", [None, 42, b"a person walks", ["a person walks"]])
def test_not_a_string(bad):
    with pytest.raises(ValueError, match="expected the description as a string"):
        parse(bad)


def test_ten_thousand_characters_are_cut_to_max_words():
    text = ("a person walks forward and then turns around " * 250)[:10_000]
    g = parse(text)
    assert g.truncated
    assert len(g.text.split()) == MAX_WORDS
    assert len(g.actions) >= 10
    for a in g.actions:
        assert a.span[1] <= len(g.text)


def test_one_huge_word_is_cut_too():
    g = parse("a" * 10_000)
    assert g.truncated and len(g.text) <= 1000
    assert g.actions == []


def test_emoji_are_dropped():
    g = parse("a person waves 👋 and jumps 🎉")
    assert [a.verb for a in g.actions] == ["wave", "jump"]
    assert "👋" not in g.text


def test_markup_is_stripped():
    g = parse("<b>a person</b> **walks** forward &amp; jumps")
    assert g.text == "a person walks forward and jumps"
    assert [a.verb for a in g.actions] == ["walk", "jump"]


@pytest.mark.parametrize("text", ["eine Person geht vorwärts", "une personne marche en avant",
                                  "一个人向前走", "человек идёт вперёд"])
def test_other_languages_give_a_graph(text):
    g = parse(text)
    assert g.text
    assert g.num_nodes == 1 + len(g.actions) + len(g.specifics)


def test_not_truncated_when_short():
    assert parse("a person walks").truncated is False
