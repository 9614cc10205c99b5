"""Compositions: aligned, continuous joins; action frame ranges that cover the sequence in order."""
import numpy as np
import pytest

from core.data.compose import Piece, align_to, compose, crop_piece, join, mirror_joints
from core.data.trajectory import facing_headings, rotate_y

from .test_data_captions import walking_joints


def root_steps(j):
    return np.linalg.norm(np.diff(j[:, 0, [0, 2]], axis=0), axis=1)


def test_align_to_places_and_turns_the_first_frame(ref_joints):
    moved = align_to(ref_joints, np.array([2.0, -1.0]), np.radians(90))
    assert moved[0, 0, [0, 2]] == pytest.approx([2.0, -1.0], abs=1e-5)
    assert np.degrees(facing_headings(moved[:1])[0]) == pytest.approx(90.0, abs=1e-3)
    # rigid: bone vectors keep their lengths, heights are untouched
    np.testing.assert_allclose(np.linalg.norm(moved - moved[:, :1], axis=-1), np.linalg.norm(ref_joints - ref_joints[:, :1], axis=-1), atol=1e-5)
    np.testing.assert_allclose(moved[..., 1], ref_joints[..., 1], atol=1e-6)


def test_join_is_continuous(ref_joints):
    a = ref_joints[:90]
    b = rotate_y(ref_joints[60:], 2.0) + [5.0, 0.0, -3.0]  # far away, facing elsewhere
    out, s = join(a, b, overlap=10)
    assert len(out) == len(a) + len(b) - 10 and s == 80
    np.testing.assert_allclose(out[:s], a[:s], atol=1e-6)
    natural = max(root_steps(a).max(), root_steps(b).max())
    assert root_steps(out).max() <= natural + 0.03  # a few cm per frame at most beyond the clips' own speed
    # the pose changes smoothly through the transition too
    def joint_steps(j):
        return np.linalg.norm(np.diff(j, axis=0), axis=-1).max(axis=1)

    # ... compared with the same stretch of the two clips it fades between
    local = max(joint_steps(a[s - 1 :]).max(), joint_steps(b[:12]).max())
    assert joint_steps(out)[s - 1 : s + 11].max() <= local + 0.05


def test_compose_actions_cover_the_sequence_in_order(ref_joints):
    walk = walking_joints(0.0, n=80)
    pieces = [
        Piece("w", walk, "walk", "proud"),
        Piece("r", ref_joints[:40], "raise-up-both-hands", "tired"),
        Piece("b", ref_joints[40:100], "bow", "normal"),
    ]
    joints, actions = compose(pieces, overlap=10)
    assert len(joints) == 80 + 40 + 60 - 2 * 10
    assert [a.verb for a in actions] == ["walk", "raise", "bow"]
    assert actions[0].text == "walks forward proudly"
    assert actions[1].text == "raises both hands in a tired way"
    same = compose([pieces[0], Piece("w2", walk, "bow", "proud")], overlap=10)[1]
    assert [a.text for a in same] == ["walks forward proudly", "bows"]  # the manner is said once
    assert actions[0].start == 0 and actions[-1].end == len(joints)
    for x, y in zip(actions, actions[1:]):
        assert x.end == y.start and x.start < x.end
    steps = root_steps(joints)
    assert steps.max() <= max(root_steps(walk).max(), root_steps(ref_joints).max()) + 0.03
    with pytest.raises(ValueError, match="at least 2"):
        compose(pieces[:1])


def test_crop_keeps_gestures_whole():
    rng = np.random.default_rng(0)
    walk = Piece("w", walking_joints(0.0, n=150), "walk", "normal")
    cropped = crop_piece(walk, 60, rng)
    assert len(cropped.joints) == 60
    # a contiguous window of the original
    k = int(np.argmin(np.abs(walk.joints[:, 0, 2] - cropped.joints[0, 0, 2])))
    np.testing.assert_allclose(walk.joints[k : k + 60], cropped.joints)
    bow = Piece("b", walking_joints(0.0, n=150), "bow", "normal")
    assert len(crop_piece(bow, 60, rng).joints) == 150


def test_mirror_swaps_sides_and_is_an_involution(ref_joints):
    m = mirror_joints(ref_joints)
    np.testing.assert_allclose(m[:, 1, 0], -ref_joints[:, 2, 0], atol=1e-7)  # left hip <- mirrored right hip
    np.testing.assert_allclose(mirror_joints(m), ref_joints, atol=1e-7)
    turn = walking_joints(90.0)
    h = facing_headings(mirror_joints(turn))
    assert np.degrees(h[-1] - h[0]) == pytest.approx(-90.0, abs=2)


def test_drawing_by_content_gives_a_rare_label_its_share():
    from core.data.compose_set import content_groups, draw_pieces
    from core.data.convert import Item

    gesture = np.zeros((40, 22, 3))
    pool = [Item(f"walk{i}", "r", "raise-up-both-hands", "normal", 39, [], [], gesture) for i in range(40)]
    pool += [Item(f"clap{i}", "r", "clap", "normal", 39, [], [], gesture) for i in range(40)]
    pool.append(Item("bow0", "r", "bow", "normal", 39, [], [], gesture))

    def bow_share(by_content):
        rng = np.random.default_rng(0)
        groups = content_groups(pool) if by_content else None
        draws = [draw_pieces(pool, 2, 196, 10, rng, groups) for _ in range(600)]
        names = [p.name for d in draws if d for p in d]
        return sum(n == "bow0" for n in names) / len(names)

    assert bow_share(False) < 0.03          # 1 of 81 clips
    assert 0.25 < bow_share(True) < 0.42    # 1 of 3 labels
