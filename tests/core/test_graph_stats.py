"""`python -m core.graph stats FILE` on real KIT-ML text, and the caption loaders."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from core.graph.__main__ import main
from core.graph.stats import graph_stats, load_texts

ROOT = Path(__file__).resolve().parents[2]


def test_load_kitml_json(shared_data):
    texts = load_texts(shared_data / "kitml-texts" / "train_sentences.json")
    assert len(texts) == 4207
    assert texts[0] == "A person is walking forwards."


def test_load_humanml3d_texts_and_lines(tmp_path):
    (tmp_path / "texts").mkdir()
    (tmp_path / "texts" / "000001.txt").write_text(
        "a person walks forward#a/DET person/NOUN#0.0#0.0\nsomeone jumps#someone/PRON#0.0#0.0\n")
    assert load_texts(tmp_path / "texts") == ["a person walks forward", "someone jumps"]
    plain = tmp_path / "captions.txt"
    plain.write_text("a person waves\n\nthe sky is blue\n")
    assert load_texts(plain) == ["a person waves", "the sky is blue"]


def test_stats_values():
    s = graph_stats(["a person walks forward and jumps", "person waves", "the sky is blue"])
    assert s["descriptions"] == 3
    assert s["actions_histogram"] == {"0": 1, "1": 1, "2": 1}
    assert abs(s["zero_action_share"] - 1 / 3) < 1e-9
    assert abs(s["mean_actions"] - 1.0) < 1e-9
    assert s["zero_action_examples"] == ["the sky is blue"]


def test_stats_command_on_kitml(shared_data, capsys):
    f = shared_data / "kitml-texts" / "train_sentences.json"
    assert main(["stats", str(f), "--limit", "80", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["descriptions"] == 80
    assert sum(s["actions_histogram"].values()) == 80
    assert s["zero_action_share"] < 0.05


def test_stats_command_prints_a_histogram(shared_data, capsys):
    f = shared_data / "kitml-texts" / "train_sentences.json"
    assert main(["stats", str(f), "--limit", "30"]) == 0
    out = capsys.readouterr().out
    assert "descriptions: 30" in out and "zero-action share" in out and "ms/sentence" in out


def test_stats_command_missing_file(tmp_path, capsys):
    assert main(["stats", str(tmp_path / "nope.json")]) == 2
    assert "no such caption file" in capsys.readouterr().err


@pytest.mark.slow   # a fresh interpreter loads spaCy again (~10 s on the shared machine)
def test_module_entry_point_runs(tmp_path):
    # the real `python -m core.graph` entry point, on a tiny file
    f = tmp_path / "c.txt"
    f.write_text("a person walks forward\n")
    out = subprocess.run([sys.executable, "-m", "core.graph", "parse", "a person jumps twice"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["actions"][0]["verb"] == "jump"
