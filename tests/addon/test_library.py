"""The local action library on real Bandai-Namco clips (a few streamed out of the shared archive into
a temp folder): scan, search by name, assign to an action, preview on a tagged SMPL-22 armature."""
from __future__ import annotations

import tarfile

import pytest

bpy = pytest.importorskip("bpy")
import addon_utils  # noqa: E402

pytestmark = pytest.mark.bpy
MODULE = "guidedmotion_addon"


def unpack_clips(src, dest, n=4):
    """The first n BVH clips of the archive (and their JSON labels) into dest."""
    names = []
    with tarfile.open(src / "bandai-namco.tar.xz", mode="r:xz") as tar:
        for member in tar:
            stem = member.name.rsplit("/", 1)[-1]
            if member.isfile() and stem.endswith((".bvh", ".json")) and "/data/" in member.name:
                (dest / stem).write_bytes(tar.extractfile(member).read())
                if stem.endswith(".bvh"):
                    names.append(stem[:-4])
            if len(names) >= n:
                break
    return sorted(names)


@pytest.fixture(scope="module")
def library(tmp_path_factory, bandai_src):
    folder = tmp_path_factory.mktemp("clips")
    return folder, unpack_clips(bandai_src, folder)


@pytest.fixture()
def addon():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mod = addon_utils.enable(MODULE, default_set=True, handle_error=lambda e: (_ for _ in ()).throw(e))
    yield mod
    addon_utils.disable(MODULE, default_set=True)


def test_scan_search_assign(addon, library):
    folder, names = library
    settings = bpy.context.scene.guidedmotion
    settings.library_dir = str(folder)
    assert bpy.ops.guidedmotion.library_scan() == {"FINISHED"}
    assert [c.name for c in settings.clips] == names
    bye = [n for n in names if "_bye_" in n]
    assert bye and settings.clips[names.index(bye[0])].labels.split()[:2] == ["bye", names[names.index(bye[0])].split("_")[2]]

    settings.library_query = "waves bye"
    assert bpy.ops.guidedmotion.library_search() == {"FINISHED"}
    assert sorted(c.name for c in settings.clips) == sorted(bye)
    assert all(c.score == pytest.approx(0.5) for c in settings.clips)  # 'bye' of 'waves bye'

    with pytest.raises(RuntimeError, match="No action selected: parse the prompt"):
        bpy.ops.guidedmotion.library_assign()
    addon.generation.fill_actions(settings, "a person walks then waves", [
        {"verb": "walk", "text": "walks", "weight": 0.4}, {"verb": "wave", "text": "waves", "weight": 0.6}])
    assert bpy.ops.guidedmotion.select_action(index=1) == {"FINISHED"}
    assert bpy.ops.guidedmotion.library_assign() == {"FINISHED"}
    wave = settings.actions[1]
    assert wave.clip_source == "BVH" and wave.clip_path == str(folder / f"{settings.clips[0].name}.bvh")
    assert settings.actions[0].clip_source == "SAMPLED"
    assert addon.clips.collect_references(settings) == {1: ("bvh", wave.clip_path)}


def test_scan_errors(addon, tmp_path):
    settings = bpy.context.scene.guidedmotion
    settings.library_dir = str(tmp_path / "missing")
    with pytest.raises(RuntimeError, match="Library folder not found"):
        bpy.ops.guidedmotion.library_scan()
    assert settings.error.startswith("Library folder not found")
    with pytest.raises(RuntimeError, match="No clip selected"):
        bpy.ops.guidedmotion.library_preview()


def test_preview_reuses_one_tagged_armature(addon, library):
    folder, names = library
    settings = bpy.context.scene.guidedmotion
    settings.library_dir = str(folder)
    bpy.ops.guidedmotion.library_scan()
    user_action = bpy.data.actions.new("mine")
    user_action.use_fake_user = True

    assert bpy.ops.guidedmotion.library_preview() == {"FINISHED"}
    previews = [o for o in bpy.data.objects if o.get(addon.library.PREVIEW_TAG)]
    assert len(previews) == 1 and previews[0].type == "ARMATURE"
    first = previews[0].animation_data.action
    assert first.name.startswith("GM preview " + names[0][:10]) and first.frame_range[1] > 10

    settings.active_clip = 1
    assert bpy.ops.guidedmotion.library_preview() == {"FINISHED"}
    assert [o for o in bpy.data.objects if o.get(addon.library.PREVIEW_TAG)] == previews
    assert previews[0].animation_data.action.name.startswith("GM preview " + names[1][:10])
    assert len([a for a in bpy.data.actions if a.get(addon.library.PREVIEW_TAG)]) == 1

    assert bpy.ops.guidedmotion.library_preview(remove=True) == {"FINISHED"}
    assert not [o for o in bpy.data.objects if o.get(addon.library.PREVIEW_TAG)]
    assert not [a for a in bpy.data.actions if a.get(addon.library.PREVIEW_TAG)]
    assert "mine" in bpy.data.actions
