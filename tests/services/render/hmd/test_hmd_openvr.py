"""The openvr backend's conversions, with pyopenvr's own structures (no headset or runtime here).

What the runtime returns (raw projection tangents, the hidden-area mesh in [0, 1] texture space,
3x4 device poses) goes through pure functions; these tests pin them to the conventions the rest
of pcvr uses: our (left, right, bottom, top) tangents and OpenGL projection, NDC y up, the z-up
scene with yaw 0 along +y, and the controller ray format the interaction service picks along.
"""

from __future__ import annotations

import ctypes

import msgpack
import numpy as np
import openvr
import pytest

from protocol import codec
from protocol import messages as M
from protocol.envelope import pack, unpack
from services.interaction.service import map_event
from services.render.hmd import openvr_hmd as O
from services.render.hmd.optics import VIVE, head_matrix, hidden_area_mesh, projection
from services.render.viewer import rig_event_value, rig_navigate


def test_projection_raw_of_a_vive_gives_the_simulated_vives_tangents():
    # GetProjectionRaw on a Vive, left eye: left, right, top, bottom (top is the negative one)
    tan = O.tangents_from_raw(-1.3963, 1.2443, -1.4703, 1.4690)
    assert tan == pytest.approx(VIVE.tangents[0])
    l, r, b, t = tan
    assert b < 0 < t and l < 0 < r


def test_projection_raw_of_an_asymmetric_headset_puts_the_larger_half_below():
    # a Rift's raw values (openvr issue #110): top -1.11, bottom +0.889; the lens centre is above
    # the panel centre, so more of the view lies below the axis
    l, r, b, t = O.tangents_from_raw(-1.06, 1.09, -1.11, 0.889)
    assert (b, t) == pytest.approx((-1.11, 0.889))
    p = projection((l, r, b, t))
    for tan_y, ndc_y in ((0.889, 1.0), (-1.11, -1.0), (0.0, (t + b) / (b - t))):
        clip = p @ np.array([0.0, tan_y, -1.0, 1.0])  # a view ray one unit ahead
        assert clip[1] / clip[3] == pytest.approx(ndc_y, abs=1e-9)
    # the same values already in a y-up order give the same frustum
    assert O.tangents_from_raw(-1.06, 1.09, 0.889, -1.11) == (l, r, b, t)


def _openvr_mesh(uv):
    verts = (openvr.HmdVector2_t * len(uv))()
    for i, (u, v) in enumerate(uv):
        verts[i].v[0], verts[i].v[1] = u, v
    mesh = openvr.HiddenAreaMesh_t()
    mesh.pVertexData = ctypes.cast(verts, type(mesh.pVertexData))
    mesh.unTriangleCount = len(uv) // 3
    return mesh, verts


def test_hidden_area_mesh_uv_becomes_ndc():
    uv = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (0.5, 0.25), (1.0, 1.0), (0.25, 0.75)]
    mesh, keep = _openvr_mesh(uv)
    got = O.mesh_uv(mesh)
    assert got == uv  # exact in float32 too
    ndc = O.hidden_mesh_ndc(got)
    assert ndc.dtype == np.float32 and ndc.shape == (6, 2)
    assert ndc.tolist() == [[-1, -1], [1, -1], [-1, 1], [0, -0.5], [1, 1], [-0.5, 0.5]]
    # v = 0 is the bottom row of an OpenGL texture: NDC y = -1, no flip
    assert ndc[0, 1] == -1.0 and ndc[2, 1] == 1.0


def test_hidden_area_mesh_round_trip_matches_the_simulated_mask():
    ndc = hidden_area_mesh(VIVE.tangents[0], VIVE.visible_tan)
    mesh, keep = _openvr_mesh([tuple(v) for v in (ndc.astype(np.float64) + 1.0) / 2.0])
    back = O.hidden_mesh_ndc(O.mesh_uv(mesh))
    assert np.abs(back - ndc).max() < 1e-6


def test_empty_and_malformed_meshes():
    mesh = openvr.HiddenAreaMesh_t()  # an HMD without a mask: NULL data, 0 triangles
    assert O.mesh_uv(mesh) == []
    with pytest.raises(ValueError, match="three vertices"):
        O.hidden_mesh_ndc([(0, 0), (1, 1)])


def test_m34_reads_an_openvr_matrix():
    m = openvr.HmdMatrix34_t()
    want = np.arange(12, dtype=np.float64).reshape(3, 4) / 4.0
    for r in range(3):
        for c in range(4):
            m.m[r][c] = want[r, c]
    got = O.m34(m)
    assert got.shape == (4, 4) and np.array_equal(got[:3], want) and np.array_equal(got[3], [0, 0, 0, 1])


@pytest.mark.parametrize("yaw,pitch", [(0.0, 0.0), (90.0, 0.0), (-35.0, 20.0), (170.0, -60.0)])
def test_controller_ray_points_where_a_head_with_that_pose_looks(yaw, pitch):
    # a device held like a head at (yaw, pitch) in the scene: its pose in tracking space
    pos = [1.5, -2.0, 1.1]
    scene_pose = head_matrix(pos, yaw, pitch)
    tracking_pose = np.linalg.inv(O.TRACKING_TO_SCENE) @ scene_pose
    origin, direction = O.controller_ray(tracking_pose[:3])
    assert origin == pytest.approx(pos)
    assert direction == pytest.approx((-scene_pose[:3, 2]).tolist())
    assert np.linalg.norm(direction) == pytest.approx(1.0)


def test_controller_ray_of_an_identity_pose_looks_along_plus_y():
    # tracking: 1.2 m up (y), pointing along -z (forward) -> scene: 1.2 up (z), along +y
    pose = [[1, 0, 0, 0.0], [0, 1, 0, 1.2], [0, 0, 1, 0.0]]
    origin, direction = O.controller_ray(pose)
    assert origin == pytest.approx([0.0, 0.0, 1.2]) and direction == pytest.approx([0.0, 1.0, 0.0])


def test_trigger_press_carries_the_ray_in_the_format_interaction_picks_along():
    pose = [[1, 0, 0, 0.25], [0, 1, 0, 1.2], [0, 0, 1, -0.5]]
    events = O.button_event(O.BUTTON_TRIGGER, True, pose)
    assert len(events) == 1
    src, kind, code, value = events[0]
    assert (src, kind, code) == ("hmd", "button", "33") and len(value) == 7 and value[0] == 1.0
    assert all(type(v) is float for v in value)
    # through the wire (msgpack float64) and the interaction's binding: a pick along that ray
    env = unpack(pack(codec.envelope(M.InputEvent(src, kind, code, value), sender="render")))
    ev = codec.decode(env)
    assert ev.value == value
    actions = map_event(ev, {}, 1.0)
    assert [a.name for a in actions] == ["pick"] and actions[0].args["ray"] == value[1:7]
    assert value[1:4] == pytest.approx([0.25, 0.5, 1.2]) and value[4:7] == pytest.approx([0.0, 1.0, 0.0])
    # release, no pose, other buttons: just pressed/released
    assert O.button_event(O.BUTTON_TRIGGER, False, pose) == [("hmd", "button", "33", [0.0])]
    assert O.button_event(O.BUTTON_TRIGGER, True, None) == [("hmd", "button", "33", [1.0])]
    assert O.button_event(O.BUTTON_GRIP, True, pose) == [("hmd", "button", "2", [1.0])]
    assert map_event(M.InputEvent("hmd", "button", "33", [1.0]), {}, 1.0)[0].args.get("ray") is None


def test_touchpad_press_reports_the_pad_position():
    events = O.button_event(O.BUTTON_TOUCHPAD, True, None, axis=(0.5, -0.25))
    assert events == [("hmd", "button", "32", [1.0]), ("hmd", "axis", "trackpad", [0.5, -0.25])]
    nav = map_event(M.InputEvent(*events[1]), {}, 2.0)
    assert nav[0] == M.RigMove(translate=[1.0, -0.5, 0.0])


def test_render_moves_the_ray_with_the_rig_at_float64():
    rig = rig_navigate(np.eye(4), M.RigMove(translate=[636500.0, 849100.0, 0.0]))
    rig = rig_navigate(rig, M.RigMove(yaw=90.0))
    value = [1.0, 0.125, 0.0, 1.5, 0.0, 1.0, 0.0]
    out = rig_event_value(rig, "button", value)
    assert out[1:4] == pytest.approx((rig @ [0.125, 0.0, 1.5, 1.0])[:3].tolist(), abs=1e-9)
    assert out[4:7] == pytest.approx([-1.0, 0.0, 0.0], abs=1e-12)  # +y turned left by 90
    assert abs(out[1] - 636500.0) < 1.0 and msgpack.unpackb(msgpack.packb(out)) == out  # float64 on the wire
    assert rig_event_value(rig, "button", [1.0]) == [1.0]
    assert rig_event_value(rig, "axis", [0.5, 0.5]) == [0.5, 0.5]


def test_an_init_error_is_the_hmd_unavailable_sentence(monkeypatch):
    """openvr.init raising (no SteamVR running) is one sentence with the no-HMD exit code, not a traceback."""
    openvr = pytest.importorskip("openvr")
    from protocol import exit_codes
    from services.render.hmd import HMDUnavailable
    from services.render.hmd.openvr_hmd import OpenVRHMD

    class InitError(Exception):
        pass

    def init(*_a, **_k):
        raise InitError("VRInitError_Init_NoServerForBackgroundApp")

    monkeypatch.setattr(openvr, "init", init)
    with pytest.raises(HMDUnavailable) as exc:
        OpenVRHMD(scale=0.1)
    assert exc.value.exit_code == exit_codes.UNAVAILABLE and str(exc.value).endswith("; use --hmd simulated.")


def test_pointer_rays_come_from_every_valid_controller_pose_only():
    poses = (openvr.TrackedDevicePose_t * 5)()
    held = [[1, 0, 0, 0.25], [0, 1, 0, 1.2], [0, 0, 1, -0.5]]
    for i in (0, 1, 2, 3):  # 0: the HMD; 1, 2: controllers; 3: a tracker
        poses[i].bPoseIsValid = True
        for r in range(3):
            for c in range(4):
                poses[i].mDeviceToAbsoluteTracking.m[r][c] = held[r][c]
    poses[2].bPoseIsValid = False  # out of the base stations' view
    rays = O.pointer_rays(poses, lambda i: i in (1, 2))
    assert len(rays) == 1
    origin, direction = rays[0]
    assert origin == pytest.approx([0.25, 0.5, 1.2]) and direction == pytest.approx([0.0, 1.0, 0.0])
    assert O.pointer_rays(poses, lambda i: False) == ()


def test_a_pointer_ray_follows_the_rig_like_a_trigger_ray():
    from services.render.viewer import rig_ray

    rig = rig_navigate(rig_navigate(np.eye(4), M.RigMove(translate=[636500.0, 849100.0, 0.0])), M.RigMove(yaw=90.0))
    ray = ([0.125, 0.0, 1.5], [0.0, 2.0, 0.0])  # not unit length: comes back unit
    assert rig_ray(rig, ray) == rig_event_value(rig, "button", [1.0, *ray[0], 0.0, 1.0, 0.0])[1:7]
