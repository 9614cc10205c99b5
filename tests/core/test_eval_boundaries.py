"""core.eval.boundaries plumbing on a random-weight tiny model and the real test-split
compositions (the numbers mean nothing on random weights; the trained model's go to docs)."""
import json
from pathlib import Path

import numpy as np
import pytest

from core.eval import boundaries
from core.models import save_random_model

DATA = Path(__file__).resolve().parents[2] / ".cache" / "datasets" / "bandai"


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    if not (DATA / "test.txt").is_file():
        pytest.fail(f"built Bandai dataset not found at {DATA}: run python -m core.data build-bandai")
    return save_random_model(tmp_path_factory.mktemp("model") / "tiny", preset="tiny")


def test_compositions_are_the_joined_ones():
    names = boundaries.compositions(DATA, "test")
    assert names and all(n.startswith("comp_test_") for n in names)
    with pytest.raises(FileNotFoundError, match="nosplit.txt not found"):
        boundaries.compositions(DATA, "nosplit")


def test_run_and_main(model_dir, tmp_path, capsys):
    res = boundaries.run(model_dir, DATA, n=2, steps=(2, 2, 2))
    assert res["n"] == 2 and len(res["items"]) == 2
    for it in res["items"]:
        meta = json.loads((DATA / "actions" / f"{it['name']}.json").read_text())
        assert len(it["pred"]) == len(meta["actions"]) == len(it["true"])
        assert it["pred"][0][0] == 0 and it["pred"][-1][1] == it["frames"]
        assert len(it["take"]) == len(it["data"]) == len(it["prior"]) == len(meta["actions"]) - 1
        assert all(e >= 0 for e in it["take"])
    assert res["take"]["boundaries"] == sum(len(it["take"]) for it in res["items"])
    assert res["take"]["mean"] == pytest.approx(np.mean([e for it in res["items"] for e in it["take"]]))
    out = tmp_path / "b.json"
    assert boundaries.main(["--model", str(model_dir), "--data", str(DATA), "--n", "1", "--steps", "2", "2", "2",
                            "--json", str(out)]) == 0
    table = capsys.readouterr().out
    assert "boundary error in frames" in table and "take" in table and "prior" in table
    assert json.loads(out.read_text())["n"] == 1
