"""The simulated headset: Vive optics, hidden-area mesh, 90 Hz clock, head paths; openvr's refusal."""

import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest

from services.render.hmd import probe
from services.render.hmd.optics import (
    VIVE,
    eye_offset,
    head_matrix,
    hidden_area_mesh,
    hidden_fraction,
    look_at_angles,
    projection,
)
from services.render.hmd.paths import builtin, from_file, resolve
from services.render.hmd.simulated import SimulatedHMD

SCENE = {"bbox_min": [-100.0, -50.0, 0.0], "bbox_max": [100.0, 50.0, 20.0]}


def test_vive_parameters():
    assert (VIVE.width, VIVE.height, VIVE.hz, VIVE.ipd) == (1080, 1200, 90.0, 0.063)
    assert VIVE.eye_size(0.15) == (162, 180)
    l, r, b, t = VIVE.tangents[0]
    assert l < -r < 0 and VIVE.tangents[1] == (-r, -l, b, t)  # asymmetric, mirrored


def test_projection_maps_frustum_edges_to_ndc():
    p = projection(VIVE.tangents[0])
    l, r, b, t = VIVE.tangents[0]
    for tx, ty, nx, ny in ((l, b, -1, -1), (r, t, 1, 1)):
        c = p @ np.array([tx * 5, ty * 5, -5.0, 1.0])
        assert np.allclose(c[:2] / c[3], (nx, ny))


def test_eyes_sit_ipd_apart_and_look_forward():
    head = head_matrix([1, 2, 3], 0.0, 0.0)
    eyes = [head @ eye_offset(e, VIVE.ipd) for e in (0, 1)]
    assert np.isclose(np.linalg.norm(eyes[1][:3, 3] - eyes[0][:3, 3]), 0.063)
    assert np.allclose(-head[:3, 2], [0, 1, 0])  # yaw 0 looks along +y
    yaw, pitch = look_at_angles([0, 0, 10], [10, 10, 0])
    fwd = -head_matrix([0, 0, 10], yaw, pitch)[:3, 2]
    assert np.allclose(fwd, np.array([10, 10, -10]) / math.sqrt(300))


def test_hidden_mesh_covers_the_corners_not_the_centre():
    mesh = hidden_area_mesh(VIVE.tangents[0], VIVE.visible_tan)
    assert mesh.shape[1] == 2 and len(mesh) % 3 == 0
    assert 0.05 < hidden_fraction(mesh) < 0.3
    tri = mesh.reshape(-1, 3, 2)

    def covered(p):
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        d = lambda u, v, w: (u[:, 0] - w[0]) * (v[:, 1] - w[1]) - (v[:, 0] - w[0]) * (u[:, 1] - w[1])
        s1, s2, s3 = d(a, b, p), d(b, c, p), d(c, a, p)
        return bool(np.any(((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))))

    assert covered((0.99, 0.99)) and covered((-0.99, -0.99))
    assert not covered((0.0, 0.0)) and not covered((0.5, 0.0))


def test_clock_runs_at_90_hz_and_counts_missed_vsyncs():
    hmd = SimulatedHMD(scale=0.1, scene=SCENE)
    t = [hmd.wait_poses().t_display for _ in range(10)]
    assert np.allclose(np.diff(t), 1 / 90, atol=1e-6)
    time.sleep(0.05)
    assert hmd.wait_poses().missed >= 3


def test_paths(tmp_path):
    orbit = builtin("orbit", SCENE)
    p0, p1 = orbit.at(0.0)[0], orbit.at(orbit.duration / 2)[0]
    assert np.allclose(p0[:2], -p1[:2], atol=1e-6) and p0[2] > 20
    fly = builtin("flyover", SCENE)
    assert fly.at(0)[0][0] < -100 and fly.at(fly.duration)[0][0] > 100
    f = tmp_path / "head.json"
    f.write_text(json.dumps([{"t": 0, "position": [0, 0, 0], "yaw": 0}, {"t": 2, "position": [2, 4, 6], "yaw": 90}]))
    rec = from_file(f)
    pos, yaw, _ = rec.at(1.0)
    assert np.allclose(pos, [1, 2, 3]) and yaw == 45
    csv = tmp_path / "head.csv"
    csv.write_text("t,x,y,z,yaw,pitch\n0,0,0,0,0,0\n1,1,1,1,10,-10\n")
    assert resolve(str(csv), SCENE).duration == 1.0
    with pytest.raises(ValueError, match="unknown head path"):
        resolve("spiral", SCENE)


def test_set_pose_and_play():
    hmd = SimulatedHMD(scale=0.1, scene=SCENE)
    hmd.set_pose([5, 6, 7], 0, 0)
    assert np.allclose(hmd.wait_poses().head[:3, 3], [5, 6, 7])
    assert hmd.play_path("orbit")["path"] == "orbit"
    assert hmd.path_state()["path"] == "orbit"


def test_openvr_and_desktop_refuse_with_one_sentence():
    for kind in ("openvr", "desktop"):
        why = probe(kind)
        assert why and why.endswith("use --hmd simulated.") and "\n" not in why


def test_pcvr_run_openvr_exits_3_with_a_sentence(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "services.launcher.cli", "run", str(tmp_path), "--hmd", "openvr"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 3
    assert (
        r.stderr.strip().startswith("pcvr run: ")
        and "simulated" in r.stderr
        and len(r.stderr.strip().splitlines()) == 1
    )
