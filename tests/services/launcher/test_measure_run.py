"""Measuring and transforming in a whole run: real processes, sockets, shared memory, a real sample.

One `pcvr run --hmd simulated` of autzen_trim (Oregon State Plane, feet, 0.01 ft grid) serves the
module. The truth comes from the LAS file itself (laspy): the API must pick two of its points
exactly and measure their distance to 1e-6; a ray must find the first point along it that brute
force over every point finds; a cloud transform must reach render and lod (their heartbeats
report the matrix they use), change the picture, and leave picking in the cloud's own
coordinates; keyboard and grip bindings must pick, measure and rotate.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from protocol import codec
from services.launcher.client import ApiError, Client
from tests.live_run import build_autzen, png_rgb, start_run, stop_run, until, wait_drawn

ROOT = Path(__file__).resolve().parents[3]
LAZ = ROOT / "data" / "autzen_trim.laz"
PCVR = str(Path(sys.executable).with_name("pcvr"))


@pytest.fixture(scope="module")
def truth():
    laspy = pytest.importorskip("laspy")
    las = laspy.read(str(LAZ))
    ints = np.c_[np.asarray(las.X), np.asarray(las.Y), np.asarray(las.Z)].astype(np.int64)
    scale, offset = np.asarray(las.header.scales), np.asarray(las.header.offsets)
    return {"ints": ints, "scale": scale, "offset": offset, "world": ints * scale + offset}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")
    proc, info, client, env = start_run(build_autzen(tmp_path_factory), base)
    yield {"proc": proc, "client": client, "info": info, "env": env}
    stop_run(proc, info)


def _changed(a: np.ndarray, b: np.ndarray) -> int:
    """Pixels that differ clearly between two screenshots."""
    return int((np.abs(a - b).max(axis=2) > 24).sum())


def _restarted(c: Client, service: str, old_pid: int) -> bool:
    """A new process of ``service`` has sent a heartbeat (until then the launcher shows the old
    process's counters and the state ``starting``)."""
    s = c.status().services[service]
    return s["alive"] and s["pid"] != old_pid and s["state"] != "starting"


def _counters(c: Client, service: str) -> dict:
    return c.status().services[service]["counters"]


def _look_down_at_centre(c: Client, info, height: float = 1.2):
    lo, hi = np.asarray(info.scene["bbox_min"]), np.asarray(info.scene["bbox_max"])
    centre, ext = (lo + hi) / 2, float((hi - lo).max())
    pos = [centre[0], lo[1] - 0.5 * ext, hi[2] + height * 0.5 * ext]
    pitch = -float(np.degrees(np.arctan2(pos[2] - centre[2], centre[1] - pos[1])))
    c.pose(pos, 0.0, pitch)
    return pos, pitch


def test_api_picks_two_known_points_and_measures_them_exactly(run, truth):
    c = run["client"]
    c.measure_clear()
    i, j = 1000, 80000
    qa, qb = truth["ints"][i], truth["ints"][j]
    # a few hundredths of a foot off: snapped onto the stored points
    a = c.pick(truth["world"][i] + [0.003, -0.002, 0.001])
    b = c.pick(truth["world"][j] + [-0.002, 0.004, 0.0])
    assert a.quantized == qa.tolist() and b.quantized == qb.tolist()
    assert np.array_equal(np.asarray(a.world), truth["world"][i])
    assert a.unit == "foot" and a.offset == pytest.approx(np.sqrt(0.003**2 + 0.002**2 + 0.001**2), abs=1e-9)
    assert a.pick_ms > 0 and a.nodes_read >= 1
    m = c.measure(a, b)
    d = (qb - qa) * truth["scale"]
    assert abs(m.slope - float(np.linalg.norm(d))) < 1e-6
    assert abs(m.horizontal - float(np.hypot(d[0], d[1]))) < 1e-6
    assert abs(m.dz - d[2]) < 1e-9 and m.vertical == pytest.approx(abs(d[2]), abs=1e-9)
    assert m.unit == "foot" and m.slope_m == pytest.approx(m.slope * 0.3048)
    listed = c.measurements()
    assert [x["id"] for x in listed.measurements] == [m.id]
    assert {p["id"] for p in listed.points} == {a.id, b.id}


def test_errors_are_one_sentence(run, truth):
    c = run["client"]
    with pytest.raises(ApiError, match=r"^no data point within 1 foot of .*\.$"):
        c.pick(truth["world"][0] + [0, 0, 500.0])
    with pytest.raises(ApiError, match=r"^there is no cloud 7 \(this run has 1: 0\.\.0\)\.$"):
        c.transform(7, scale=2.0)
    with pytest.raises(ApiError, match="no picked point 'p999'"):
        c.measure("p999", "p1")
    with pytest.raises(ApiError, match="scope must be resident or all"):
        c.pick(truth["world"][0], scope="visible")
    with pytest.raises(ApiError, match="scale must be a positive number"):
        c.transform(0, scale=-1.0)
    assert c.status().services["interaction"]["alive"]


def test_cli_measure_pick_and_error(run, truth):
    w = truth["world"][5000]
    cmd = [PCVR, "api", "--run", run["info"].run_dir, "measure", "pick", *map(str, w)]
    out = subprocess.run(cmd, capture_output=True, text=True, env=run["env"], timeout=60)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["quantized"] == truth["ints"][5000].tolist()
    bad = subprocess.run(
        [PCVR, "api", "--run", run["info"].run_dir, "transform", "3", "--scale", "2"],
        capture_output=True,
        text=True,
        env=run["env"],
        timeout=60,
    )
    assert bad.returncode != 0 and json.loads(bad.stdout.splitlines()[0])["status"] == "error"


def test_ray_finds_the_first_point_brute_force_finds(run, truth):
    c = run["client"]
    model = np.asarray(run["info"].scene["models"][0], np.float64).reshape(4, 4)
    w = truth["world"]
    for i in (2000, 60000):
        o_world = w[i] + [0.004, 0.0, 300.0]
        r = 0.05
        v = w - o_world
        t = -v[:, 2]  # straight down
        perp = np.hypot(v[:, 0], v[:, 1])
        ok = (t > 0) & (perp <= r)
        expect = truth["ints"][np.nonzero(ok)[0][np.argmin(t[ok])]]
        hit = c.pick_ray(o_world, [0, 0, -1], frame="world", radius=r, scope="all")
        assert hit.quantized == expect.tolist()
        assert hit.ray_t == pytest.approx(float(t[ok].min()), abs=1e-6)
        # the same ray in the scene frame (through the cloud's model matrix)
        o_scene = model[:3, :3] @ o_world + model[:3, 3]
        assert c.pick_ray(o_scene, [0, 0, -1], radius=r, scope="all").quantized == expect.tolist()


def test_transform_reaches_render_and_lod_changes_the_picture_and_keeps_world_picks(run, truth):
    c, info = run["client"], run["info"]
    _look_down_at_centre(c, info)
    wait_drawn(c, info)
    time.sleep(1.0)
    before = png_rgb(c.screenshot("left"))
    initial = list(map(float, info.scene["models"][0]))
    out = c.transform(0, rotate_z=90.0, scale=0.5)
    m = out.matrix
    assert out.scale == pytest.approx(0.5) and out.rotate_z_deg == pytest.approx(90.0)
    assert m != initial
    until(lambda: _counters(c, "render").get("model_0") == m, 20, "render to use the new matrix")
    until(lambda: _counters(c, "lod").get("model_0") == m, 20, "lod to cull with the new matrix")
    time.sleep(1.0)
    after = png_rgb(c.screenshot("left"))
    from services.render.pipeline.colors import BACKGROUND

    rgb = before[..., :3].astype(np.int16)
    drawn = int(
        ((rgb.max(axis=2) > 0) & (np.abs(rgb - np.asarray(BACKGROUND)).max(axis=2) > 2)).sum()
    )  # not sky, not mask
    assert drawn > 200
    changed = _changed(before, after) / drawn
    assert changed > 0.3, f"only {changed:.1%} of the cloud's pixels changed after rotating and halving it"
    # picking in the scene undoes the transform: the same world point comes back
    M = np.asarray(m).reshape(4, 4)
    i = 3000
    scene = M[:3, :3] @ truth["world"][i] + M[:3, 3]
    p = c.pick(scene, frame="scene", radius=0.01)
    assert p.quantized == truth["ints"][i].tolist()
    assert np.allclose(p.scene, scene, atol=1e-6)
    # reset: back to the launcher's arrangement, the picture with it
    back = c.transform(0, reset=True)
    assert back.matrix == initial
    until(lambda: _counters(c, "render").get("model_0") == initial, 20, "render to reset")
    until(lambda: _counters(c, "lod").get("model_0") == initial, 20, "lod to reset")
    time.sleep(1.0)
    again = png_rgb(c.screenshot("left"))
    assert _changed(before, again) / drawn < changed / 2


def test_keyboard_picks_measure_and_grip_drag_rotates(run):
    c, info = run["client"], run["info"]
    c.measure_clear()
    lo, hi = np.asarray(info.scene["bbox_min"]), np.asarray(info.scene["bbox_max"])
    centre = (lo + hi) / 2
    spots = [centre + [-150.0, 0, 0], centre + [150.0, 60.0, 0]]
    for k, s in enumerate(spots):
        c.pose([s[0], s[1], hi[2] + 400.0], 0.0, -90.0)  # straight down
        wait_drawn(c, info)
        time.sleep(0.5)
        c.send_input("key", "m", [1.0])
        c.send_input("key", "m", [0.0])
        until(lambda: len(c.measurements().points) == k + 1, 20, f"pick {k + 1}")
    listed = c.measurements()
    assert listed.pending is None and len(listed.measurements) == 1
    pts = {p["id"]: p for p in listed.points}
    m = listed.measurements[0]
    from services.render.hmd.optics import VIVE, projection

    height = png_rgb(c.screenshot("left")).shape[0]
    tan_6px = 6.0 / (projection(VIVE.tangents[0])[1, 1] * height / 2)  # the default pick cone
    for pid, s in zip((m["a"], m["b"]), spots):
        # the first point in the eye centre's line of sight, straight below the head
        p = pts[pid]
        off = float(np.hypot(*(np.asarray(p["scene"][:2]) - s[:2])))
        assert off == pytest.approx(p["offset"], abs=1e-6)  # the ray is vertical
        assert off <= p["ray_t"] * tan_6px + 1e-9
        assert p["scene"][2] < hi[2] + 1.0 and p["how"].startswith("trigger")
    assert m["horizontal"] == pytest.approx(np.hypot(*(spots[1] - spots[0])[:2]), abs=2 * 460 * tan_6px)
    # hold the grip, drag 40 px: the selected cloud turns by 10 degrees about its centre
    before = _counters(c, "render").get("transforms", 0)
    c.send_input("button", "grip", [1.0])
    c.send_input("move", "look", [40.0, 0.0])
    c.send_input("button", "grip", [0.0])
    c.send_input("move", "look", [40.0, 0.0])  # released: turns the view, not the cloud
    until(lambda: _counters(c, "render").get("transforms", 0) > before, 20, "the drag to reach render")
    mat = np.asarray(_counters(c, "render")["model_0"]).reshape(4, 4)
    assert np.degrees(np.arctan2(mat[1, 0], mat[0, 0])) == pytest.approx(10.0, abs=1e-6)
    c.transform(0, reset=True)


def test_killed_interaction_and_render_keep_measurements_and_transforms(run, truth):
    c = run["client"]
    c.measure_clear()
    a, b = c.pick(truth["world"][10]), c.pick(truth["world"][20])
    m = c.measure(a, b)
    turned = c.transform(0, rotate_z=45.0).matrix
    until(lambda: _counters(c, "render").get("model_0") == turned, 20, "render to turn the cloud")
    old = c.status().services["interaction"]["pid"]
    os.kill(old, signal.SIGKILL)
    until(lambda: _restarted(c, "interaction", old), 40, "interaction to be restarted")
    listed = until(lambda: c.measurements(), 20, "the restarted interaction to answer")
    assert listed.measurements == [codec.body_of(m)]
    assert c.pick(truth["world"][30]).id == f"p{int(b.id[1:]) + 1}"  # numbering carries on
    assert c.transform(0).matrix == turned  # the transform is still in force
    assert _counters(c, "render")["model_0"] == turned
    # a restarted render starts from the launcher's arrangement and gets the matrix within a second
    old = c.status().services["render"]["pid"]
    os.kill(old, signal.SIGKILL)
    until(
        lambda: _restarted(c, "render", old) and _counters(c, "render").get("model_0") == turned,
        60,
        "the restarted render to use the transform",
    )
    c.transform(0, reset=True)


def test_navigate_teleports_the_head_and_resets(run):
    c = run["client"]
    p0 = [10.0, -300.0, 150.0]
    c.pose(p0, 0.0, -30.0)
    head = lambda: np.asarray(c.status().head, np.float64).reshape(4, 4)[:3, 3]
    until(lambda: np.allclose(head(), p0, atol=1e-9), 20, "the held pose")
    target = [123.25, 45.5, 80.0]
    out = c.navigate(teleport=target)
    assert np.allclose(np.asarray(out.translate) + p0, target)
    until(lambda: np.allclose(head(), target, atol=1e-6), 20, "the head at the teleport target")
    c.navigate(reset=True)
    until(lambda: np.allclose(head(), p0, atol=1e-9), 20, "the head back after reset")
    with pytest.raises(ApiError, match="navigate needs"):
        c.navigate()
