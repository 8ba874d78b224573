"""The viewer's place: eye matrices, rig navigation, the view file that survives a restart."""

import numpy as np
import pytest

from protocol import messages as M
from services.render.hmd.optics import head_matrix
from services.render.hmd.simulated import SimulatedHMD
from services.render.viewer import eye_views, rig_navigate


def test_eye_views_and_rig():
    hmd = SimulatedHMD(scale=0.1, scene={})
    head = head_matrix([10, 0, 2], 0, 0)
    views, projs, tans = eye_views(hmd, head)
    left_eye = np.linalg.inv(views[0])[:3, 3]
    assert np.allclose(left_eye, [10 - 0.0315, 0, 2])
    rig = rig_navigate(np.eye(4), M.RigMove(translate=[1, 2, 3]))
    assert np.allclose(rig[:3, 3], [1, 2, 3])
    turned = rig_navigate(rig, M.RigMove(yaw=90))  # no pivot given: about the rig's translation
    assert np.allclose(turned[:3, 3], [1, 2, 3]) and np.allclose(turned[:3, 0], [0, 1, 0], atol=1e-12)
    assert np.allclose(rig_navigate(turned, M.RigMove(reset=True)), np.eye(4))


def test_a_turn_is_in_place_about_the_head():
    """A simulated/desktop head lives in scene coordinates: turning must not swing it around the
    scene origin. Render passes the head's scene position ((rig @ hmd head)[:3, 3]) as the pivot."""
    hmd_head = head_matrix([10, 0, 2], 0, 0)
    for rig in (np.eye(4), rig_navigate(np.eye(4), M.RigMove(translate=[3, -4, 1], yaw=30))):
        head = rig @ hmd_head
        turned = rig_navigate(rig, M.RigMove(yaw=90), pivot=head[:3, 3])
        new_head = turned @ hmd_head
        assert np.allclose(new_head[:3, 3], head[:3, 3], atol=1e-9)  # stays where it stands
        assert np.allclose(new_head[:3, :3], rig_navigate(np.eye(4), M.RigMove(yaw=90))[:3, :3] @ head[:3, :3])
    # translate then turn: the pivot is where the head stood (the turn applies after the translation)
    head = hmd_head
    moved = rig_navigate(np.eye(4), M.RigMove(yaw=45, translate=[1, 0, 0]), pivot=head[:3, 3])
    assert np.allclose((moved @ hmd_head)[:3, 3], [11, 0, 2])


def test_the_view_survives_a_restart_through_the_run_dir(tmp_path):
    """Render writes rig + simulated pose (or playing path) to the run dir; a new render reads it back."""
    import time

    from services.render.viewer import restore_view, view_state, write_view

    scene = {"bbox_min": [0, 0, 0], "bbox_max": [100, 50, 20]}
    a = SimulatedHMD(scale=0.1, scene=scene)
    a.set_pose([10, -5, 30], 25.0, -12.0)
    rig = rig_navigate(np.eye(4), M.RigMove(translate=[1, 2, 3], yaw=30), pivot=[10, -5, 30])
    write_view(tmp_path, view_state(rig, a, None))
    b = SimulatedHMD(scale=0.1, scene=scene)
    rig_b, path = restore_view(tmp_path, b)
    assert path is None and np.allclose(rig_b, rig, atol=1e-12, rtol=0)
    assert np.allclose(b.wait_poses().head, a.wait_poses().head, atol=1e-12, rtol=0)
    # a playing path goes on where it was
    a.play_path("orbit", 1.0, True)
    note = {"spec": "orbit", "speed": 1.0, "loop": True, "t0_wall": time.time() - (time.monotonic() - a._path_t0)}
    write_view(tmp_path, view_state(np.eye(4), a, note))
    c = SimulatedHMD(scale=0.1, scene=scene)
    _, path = restore_view(tmp_path, c)
    assert path["spec"] == "orbit" and abs(c._path_t0 - a._path_t0) < 0.05
    # no file (first start) or a broken one: identity rig, the HMD's own start
    (tmp_path / "render_view.json").write_text("{not json")
    rig_d, path = restore_view(tmp_path, SimulatedHMD(scale=0.1, scene=scene))
    assert path is None and np.allclose(rig_d, np.eye(4))


def test_pitch_about_a_pivot_place_and_their_order():
    from services.render.hmd.optics import look_at_angles

    eye, pivot = np.array([0.0, -10.0, 5.0]), np.array([0.0, 0.0, 0.0])
    hmd_head = head_matrix(eye, *look_at_angles(eye, pivot))
    rig = rig_navigate(np.eye(4), M.RigMove(translate=[1.0, 2.0, 0.0]))  # any rig under it
    head = rig @ hmd_head
    p = pivot + [1.0, 2.0, 0.0]
    tilted = rig_navigate(rig, M.RigMove(pitch=-20.0, pivot=p.tolist()), head=head) @ hmd_head
    assert np.isclose(np.linalg.norm(tilted[:3, 3] - p), np.linalg.norm(head[:3, 3] - p))
    f0, f1 = -head[:3, 2], -tilted[:3, 2]
    assert np.isclose(np.degrees(np.arcsin(f1[2]) - np.arcsin(f0[2])), -20.0)
    assert np.allclose(np.cross(f1, (p - tilted[:3, 3]) / np.linalg.norm(p - tilted[:3, 3])), 0, atol=1e-12)
    assert np.allclose(tilted[:3, 0], head[:3, 0])  # about the head's right axis: no roll
    # place: the head lands exactly there, whatever the rig and the hmd head were
    target = head_matrix([100.0, 50.0, 30.0], 45.0, -60.0)
    placed = rig_navigate(rig, M.RigMove(place=target.ravel().tolist()), head=head)
    assert np.allclose(placed @ hmd_head, target)
    # place, then a yaw about the placed head, then a translation
    m = M.RigMove(place=target.ravel().tolist(), yaw=90.0, translate=[0.0, 0.0, 1.0])
    both = rig_navigate(rig, m, head=head) @ hmd_head
    assert np.allclose(both[:3, 3], target[:3, 3] + [0, 0, 1])
    with pytest.raises(ValueError, match="place"):
        M.RigMove(place=[1.0] * 15).check()
    with pytest.raises(ValueError, match="pivot"):
        M.RigMove(pivot=[0.0, float("nan"), 0.0]).check()
