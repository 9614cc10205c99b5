"""Vocabulary coverage of real descriptions (core.eval.coverage): the share with every parsed action known."""
import json

from core.eval.coverage import coverage, main, parsed_verbs


def _model(tmp_path, name, verbs):
    d = tmp_path / name
    d.mkdir()
    (d / "vocabulary.json").write_text(json.dumps({"verbs": {v: 1 for v in verbs}}))
    return d


def test_coverage_counts_descriptions_with_every_action_known():
    texts = ["a person walks forward", "a man walks forward and then jumps", "a woman jumps twice", "hello there"]
    parsed = parsed_verbs(texts)
    assert parsed[0] == ["walk"] and parsed[1] == ["walk", "jump"] and parsed[3] == []
    r = coverage(texts, {"walk"}, parsed=parsed)
    assert (r["n"], r["covered"], r["no_action"]) == (4, 1, 1)
    assert r["misses"]["jump"] == 2  # counted once per description
    assert coverage(texts, {"walk", "jump"}, parsed=parsed)["covered"] == 3


def test_cli_compares_models_on_one_parse(tmp_path, capsys):
    texts = tmp_path / "t.txt"
    texts.write_text("a person walks forward\na man jumps twice\n")
    a, b = _model(tmp_path, "a", ["walk"]), _model(tmp_path, "b", ["walk", "jump"])
    assert main(["--model", str(a), "--model", str(b), "--texts", str(texts), "--kitml", "", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out[str(a)]["t.txt"]["covered"] == 1 and out[str(a)]["t.txt"]["misses"] == {"jump": 1}
    assert out[str(b)]["t.txt"]["share"] == 1.0
