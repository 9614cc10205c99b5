"""Model folders of an older format fail with a message that says what to do."""
import json

import pytest

from core.models.io import FORMAT, ModelFolderError, load_model, save_random_model


def test_old_format_folder_says_how_to_rebuild(tmp_path):
    folder = save_random_model(tmp_path / "m", preset="tiny")
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["format"] == FORMAT
    load_model(folder)                                   # the current format loads
    manifest["format"] = "guidedmotion-model/1"
    (folder / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ModelFolderError, match=r"older format.*train_default\.sh"):
        load_model(folder)
