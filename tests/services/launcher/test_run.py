"""A whole run: real processes, real sockets, real shared memory, a real sample, driven by the API.

One run (autzen_trim, 110k points, simulated Vive at scale 0.15 = 162x180 per eye on llvmpipe)
serves every test in this module; the last ones kill -9 each service in turn and the teardown
stops the launcher with SIGINT (Ctrl-C) and checks that no segment of the run is left in /dev/shm.
"""

from __future__ import annotations

import io
import json
import os
import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from protocol import codec, shm
from services.launcher.client import ApiError, Client
from services.render.hmd.optics import VIVE, eye_offset, projection
from tests.live_run import start_run, stop_run, until, wait_drawn

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from services.loader.build import build_dataset

    out = tmp_path_factory.mktemp("data") / "autzen.pcvr"
    build_dataset([str(ROOT / "data" / "autzen_trim.laz")], str(out), leaf_size=10000)
    return str(out)


@pytest.fixture(scope="module")
def run(dataset, tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")
    proc, info, client, env = start_run(dataset, base)
    yield {"proc": proc, "client": client, "info": info, "base": base}
    stop_run(proc, info)  # Ctrl-C (test_cleanup covers SIGTERM)
    assert not (Path(info.run_dir) / "run.json").exists()
    for name, pid in info.pids.items():
        if name != "launcher":
            with pytest.raises(ProcessLookupError):
                os.kill(pid, 0)


def test_status_every_service_alive(run):
    st = run["client"].status()
    assert set(st.services) == {"loader", "lod", "render", "interaction"}
    assert all(s["alive"] and s["pid"] > 0 for s in st.services.values())
    assert shm.segments(run["info"].shm_prefix) == [run["info"].pool["name"]]


def _drawn(img: np.ndarray) -> np.ndarray:
    """Pixels with a point on them: neither the sky (the pipeline's opaque clear colour), nor the
    black hidden-area mask, nor transparent (the simple pass clears to transparent black)."""
    from services.render.pipeline.colors import BACKGROUND

    rgb = img[..., :3].astype(np.int16)
    return (img[..., 3] > 0) & (rgb.max(axis=2) > 0) & (np.abs(rgb - np.asarray(BACKGROUND)).max(axis=2) > 2)


def _png(data: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(data)).convert("RGBA"))


def _bbox_pixels(info, position, yaw, pitch, eye: int, size) -> tuple[float, float, float, float]:
    """Screen rectangle (x0, y0, x1, y1; row 0 = top) covering the projected scene box."""
    from services.render.hmd.optics import head_matrix

    view = np.linalg.inv(head_matrix(position, yaw, pitch) @ eye_offset(eye, VIVE.ipd))
    clip = projection(VIVE.tangents[eye]) @ view
    lo, hi = np.asarray(info.scene["bbox_min"]), np.asarray(info.scene["bbox_max"])
    corners = np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    c = corners @ clip.T
    ndc = c[:, :2] / c[:, 3:4]
    w, h = size
    xs, ys = (ndc[:, 0] + 1) / 2 * w, (1 - ndc[:, 1]) / 2 * h
    return xs.min(), ys.min(), xs.max(), ys.max()


def test_screenshots_show_points_where_the_data_is(run):
    c, info = run["client"], run["info"]
    lo, hi = np.asarray(info.scene["bbox_min"]), np.asarray(info.scene["bbox_max"])
    centre, ext = (lo + hi) / 2, float((hi - lo).max())
    # from the south, above, looking north and down at the centre; the box fills part of the view
    pos = [centre[0], lo[1] - 0.6 * ext, hi[2] + 0.5 * ext]
    yaw, pitch = 0.0, -float(np.degrees(np.arctan2(pos[2] - centre[2], centre[1] - pos[1])))
    c.pose(pos, yaw, pitch)
    wait_drawn(c, info)
    time.sleep(1.0)
    for eye, name in ((0, "left"), (1, "right")):
        img = _png(c.screenshot(name))
        h, w = img.shape[:2]
        drawn = _drawn(img)
        assert drawn.mean() > 0.01, f"{name}: only {drawn.mean():.3%} of pixels drawn"
        x0, y0, x1, y1 = _bbox_pixels(info, pos, yaw, pitch, eye, (w, h))
        ys, xs = np.nonzero(drawn)
        inside = (xs >= x0 - 2) & (xs <= x1 + 2) & (ys >= y0 - 2) & (ys <= y1 + 2)
        assert inside.mean() > 0.98, f"{name}: drawn pixels outside the data's projected box"
    # looking up into the sky: nothing to draw
    c.pose(pos, 0.0, 80.0)
    until(lambda: c.stats(frames=3).points["max"] == 0, 30, "an empty view")
    img = _png(c.screenshot("left"))
    assert _drawn(img).mean() < 0.001
    c.path_play("overview")


def test_config_get_set(run):
    c = run["client"]
    assert c.config_get("edl.strength").value == 1.0
    assert c.config_set("edl.strength", "2.5").changed == {"edl.strength": 2.5}
    assert c.config_get().values["edl.strength"] == 2.5
    assert c.config_get().values["elevation.min"] is None  # NaN on the wire is null
    with pytest.raises(ApiError, match="expects"):
        c.config_set("msaa", 3)
    with pytest.raises(ApiError, match="unknown config key"):
        c.config_set("no.such.key", 1)
    cfg = json.loads((Path(run["info"].run_dir) / "config.json").read_text())
    assert cfg["edl.strength"] == 2.5  # restarted services start from here


def test_stats_over_frames(run):
    s = run["client"].stats(frames=20)
    assert s.frames == 20 and s.cpu_ms["n"] == 20
    for k in ("drain_ms", "upload_ms", "draw_ms", "submit_ms", "wall_ms", "gpu_ms"):
        d = getattr(s, k)
        assert d["n"] > 0 and d["p99"] >= d["p50"] >= 0
    t0 = time.monotonic()
    past = run["client"].stats(frames=10, past=True)
    assert past.frames == 10 and time.monotonic() - t0 < 2.0


@pytest.mark.parametrize(
    "payload,match",
    [
        (b"this is not json", "not a JSON message"),
        (b'{"type": "make_coffee", "id": "7"}', "unknown request type 'make_coffee'"),
        (b'{"type": "status", "v": "2.0", "id": "8"}', "speaks pcvr protocol 2.0"),
        (b'{"type": "stats", "id": "9", "body": {"frames": -3}}', "frames"),
        (b'{"type": "screenshot", "id": "10", "body": {"eye": "third"}}', "left or right"),
        (b'{"type": "pose_set", "id": "11", "body": {}}', "position"),
        (b"[]", "map/object"),
    ],
)
def test_malformed_and_unknown_requests_get_errors(run, payload, match):
    reply = run["client"].raw(payload)
    assert reply["status"] == "error" and match in reply["error"]
    assert run["client"].status().services["render"]["alive"]


def test_extra_fields_are_ignored(run):
    reply = run["client"].raw(
        b'{"type": "config_get", "id": "x", "v": "1.7", "body": {"key": "fill", "shiny": 1}, "more": 2}'
    )
    assert reply["status"] == "ok" and reply["body"]["value"] is False


@pytest.mark.parametrize("name", ["loader", "lod", "interaction", "render"])
def test_kill_9_each_service_is_restarted(run, name):
    c, info = run["client"], run["info"]
    head0 = None
    if name == "render":  # the viewer stands somewhere: a restarted render puts them back there
        lo, hi = np.asarray(info.scene["bbox_min"]), np.asarray(info.scene["bbox_max"])
        pos = [float(lo[0]) + 3.25, float(lo[1]) - 4.5, float(hi[2]) + 6.0]
        c.pose(pos, 25.0, -12.0)
        head0 = until(
            lambda: (lambda h: h if h and np.allclose(np.reshape(h, (4, 4))[:3, 3], pos) else None)(c.status().head),
            10,
            "the head at the pose",
        )
        time.sleep(0.6)  # render saves its view a few times a second
    if name != "render":  # restarted from the fork server once it is up (it starts when the run has settled)
        _fork_server_ready(info)
    st = c.status()
    old_pid, restarts = st.services[name]["pid"], st.services[name]["restarts"]
    frames0 = st.frames
    os.kill(old_pid, signal.SIGKILL)
    if name != "render":
        # render keeps producing frames while the other service is down and restarting
        until(lambda: c.status().frames > frames0 + 3, 20, "frames during the outage")
    new = until(
        lambda: (
            lambda s: (
                s
                if s["alive"] and s["pid"] != old_pid and s["restarts"] > restarts and s["state"] != "starting"
                else None
            )
        )(c.status().services[name]),
        60,
        f"{name} restarted",
    )
    assert new["pid"] != old_pid
    assert new["forked"] is (name != "render")
    frames1 = c.status().frames
    until(lambda: c.status().frames > frames1 + 3, 60, "frames after the restart")
    if head0 is not None:
        head1 = until(
            lambda: (lambda s: s.head if s.services["render"]["pid"] == new["pid"] else None)(c.status()),
            10,
            "the new render's head",
        )
        assert np.allclose(np.reshape(head1, (4, 4)), np.reshape(head0, (4, 4)), atol=1e-6, rtol=0), (head0, head1)
    assert shm.segments(info.shm_prefix) == [info.pool["name"]]  # only the launcher's pool
    if name == "loader":  # the restarted loader serves loads again: a colour switch reloads every node
        c.config_set("color_scheme", "classification")
        until(
            lambda: (
                c.stats(frames=3).points["mean"] > 0 and c.status().services["loader"]["counters"].get("nodes", 0) > 0
            ),
            60,
            "loads after restart",
        )
        c.config_set("color_scheme", "rgb")


def test_two_services_killed_together_restart_one_after_the_other(run):
    c, info = run["client"], run["info"]
    seen = len(_log(info))
    # without the fork server both start from fresh interpreters (a second each): the loader's
    # start-up certainly holds lod's restart (a forked one may be over before lod's is due)
    os.kill(_fork_server_ready(info), signal.SIGKILL)
    st = c.status().services
    old = {n: st[n]["pid"] for n in ("loader", "lod")}
    frames0 = c.status().frames
    for pid in old.values():
        os.kill(pid, signal.SIGKILL)
    for name in old:
        until(
            lambda name=name: (lambda s: s["alive"] and s["pid"] != old[name] and s["state"] != "starting")(
                c.status().services[name]
            ),
            60,
            f"{name} restarted",
        )
    until(lambda: c.status().frames > frames0 + 5, 30, "frames through both restarts")
    lines = _log(info)[seen:].splitlines()
    # loader comes first among the services: it starts, lod waits for its first heartbeat
    held = [i for i, line in enumerate(lines) if "lod restarts once loader has started" in line]
    assert held, "\n".join(lines[-30:])
    started = {n: [i for i, line in enumerate(lines) if f"started {n} (pid" in line] for n in old}
    assert started["loader"] and started["lod"] and started["loader"][0] < held[0] < started["lod"][0]


def _log(info) -> str:
    return (Path(info.run_dir) / "pcvr.log").read_text(errors="replace")


def _restarted(c, name: str, old_pid: int) -> dict:
    return until(
        lambda: (lambda s: s if s["alive"] and s["pid"] != old_pid and s["state"] != "starting" else None)(
            c.status().services[name]
        ),
        60,
        f"{name} restarted",
    )


def _fork_server_ready(info) -> int:
    """The pid of the run's current fork server, once it is ready."""

    def ready():
        servers = re.findall(r"started the fork server \(pid (\d+)\)", _log(info))
        if not servers or f"fork server ready (pid {servers[-1]}," not in _log(info):
            return None
        try:  # and still running: a killed one is seen, and replaced, once the run has settled again
            with open(f"/proc/{servers[-1]}/stat") as f:
                return int(servers[-1]) if f.read().rsplit(")", 1)[1].split()[0] != "Z" else None
        except FileNotFoundError:
            return None

    return until(ready, 60, "the fork server ready")


def test_without_the_fork_server_a_restart_execs_and_the_server_comes_back(run):
    c, info = run["client"], run["info"]
    server = _fork_server_ready(info)
    os.kill(server, signal.SIGKILL)
    old = c.status().services["lod"]["pid"]
    os.kill(old, signal.SIGKILL)
    new = _restarted(c, "lod", old)
    assert new["forked"] is False  # the next server is still importing: lod comes from a fresh interpreter
    gone = f"the fork server (pid {server}) exited (signal SIGKILL); starting it again"
    until(lambda: gone in _log(info), 30, "the dead fork server noticed")  # once every service has settled
    assert _fork_server_ready(info) != server
    old = new["pid"]
    os.kill(old, signal.SIGKILL)
    assert _restarted(c, "lod", old)["forked"] is True


def _render_ready(c, old_pid):
    s = c.status().services["render"]
    return s if s["ready"] and s["pid"] not in (0, old_pid) else None


def test_render_froze_its_start_up_objects_out_of_the_collectors_reach(run):
    counters = until(
        lambda: (lambda s: s["counters"] if s["ready"] and s["counters"].get("frame", 0) > 10 else None)(
            run["client"].status().services["render"]
        ),
        30,
        "render a few frames in",
    )
    assert counters["gc_frozen_objects"] > 10_000  # numpy, pyarrow, zmq, moderngl and the pipeline
    assert counters["gc_collections"] >= 0 and counters["gc_longest_ms"] >= 0.0


def test_command_right_after_a_render_kill_is_held_until_the_new_render_listens(run):
    c, info = run["client"], run["info"]
    st = until(
        lambda: (lambda s: s if s["ready"] and s["counters"].get("frame", 0) > 10 else None)(
            c.status().services["render"]
        ),
        30,
        "render a few frames in",
    )
    old_pid, old_frame = st["pid"], st["counters"]["frame"]
    lo, hi = np.asarray(info.scene["bbox_min"]), np.asarray(info.scene["bbox_max"])
    pos = [float((lo[0] + hi[0]) / 2), float(lo[1]) - 5.0, float(hi[2]) + 7.0]
    result: dict = {}

    def pose():  # a second client: the pose waits while we watch status
        with Client(info, timeout=30) as c2:
            t0 = time.monotonic()
            try:
                result["reply"] = c2.pose(pos, 30.0, -10.0)
            except ApiError as exc:
                result["error"] = str(exc)
            result["s"] = time.monotonic() - t0

    os.kill(old_pid, signal.SIGKILL)
    import threading

    th = threading.Thread(target=pose)
    th.start()
    assert c.config_set("edl.strength", 1.5).changed == {"edl.strength": 1.5}  # the launcher's own: at once
    starting = []
    while th.is_alive():
        s = c.status().services["render"]
        if not s["ready"]:
            starting.append(s)
        time.sleep(0.02)
    th.join()
    assert "error" not in result, result
    assert result["reply"].position == pos and result["s"] < 15
    # while render restarted, status showed nothing of the dead process
    assert starting, "never saw render restarting"
    for s in starting:
        assert s["counters"] == {} and s["heartbeat_age_s"] is None, s
        assert s["state"] in ("starting", "restarting") and (s["pid"] != old_pid or not s["alive"]), s
    new = until(lambda: _render_ready(c, old_pid), 30, "render ready")
    assert new["counters"]["frame"] < old_frame
    # the held pose reached the new render: its head is where we put it
    head = until(
        lambda: (lambda h: h if h and np.allclose(np.reshape(h, (4, 4))[:3, 3], pos) else None)(c.status().head),
        10,
        "the new render's head at the pose",
    )
    assert np.allclose(np.reshape(head, (4, 4))[:3, 3], pos)
    c.config_set("edl.strength", 1.0)
    c.path_play("overview")


def test_command_to_a_render_that_never_comes_up_is_refused_in_one_sentence(run):
    c = run["client"]
    old_pid = c.status().services["render"]["pid"]
    os.kill(old_pid, signal.SIGKILL)
    # catch the new render before its first heartbeat and freeze it there
    new = until(
        lambda: (lambda s: s if s["alive"] and s["pid"] != old_pid else None)(c.status().services["render"]),
        20,
        "the new render process",
        step=0.01,
    )
    os.kill(new["pid"], signal.SIGSTOP)
    try:
        assert not c.status().services["render"]["ready"]
        t0 = time.monotonic()
        with pytest.raises(ApiError) as err:
            c.pose([0.0, 0.0, 10.0])
        assert str(err.value) == "render is restarting; try again."
        assert 10 < time.monotonic() - t0 < 20
    finally:
        os.kill(new["pid"], signal.SIGKILL)
    until(lambda: _render_ready(c, new["pid"]), 60, "render back")
    c.path_play("overview")


def test_status_and_stats_carry_the_dynamic_budget(run):
    c = run["client"]
    lod = until(
        lambda: (lambda s: s if s["ready"] and "budget" in s["counters"] else None)(c.status().services["lod"]),
        30,
        "lod's budget counters",
    )
    budget = c.config_get("budget").value
    st = c.status()
    f = st.frame
    assert f["source"] == "lod" and f["budget"] == budget  # dynamic_budget=off: the configured one
    assert f["dynamic_budget"] is False and f["target_fps"] == c.config_get("target_fps").value
    assert f["frame_ms_avg"] is not None and f["frame_ms_avg"] > 0 and 0 <= f["age_s"] < 2
    assert lod["counters"]["budget"] == budget
    s = c.stats(frames=10)
    assert s.budget["last"] == s.budget["min"] == s.budget["max"] == budget
    assert s.frame["budget"] == budget and s.frame["dynamic_budget"] is False
    c.config_set({"dynamic_budget": True, "target_fps": 30.0})
    try:
        f = until(
            lambda: (lambda f: f if f["dynamic_budget"] and f["target_fps"] == 30.0 else None)(c.status().frame),
            20,
            "the controller switched on",
        )
        assert f["target_ms"] == pytest.approx(1000 / 30.0)
        # the floor is the scene's (the root of the cloud in view), and the limit is said
        f = until(lambda: (lambda f: f if f["budget_floor"] else None)(c.status().frame), 20, "the scene's floor")
        assert 0 < f["budget_floor"] < 100_000 and f["budget"] >= f["budget_floor"]
        assert f["budget_limit"] in ("", "floor", "scene", "max_budget")
        assert f["target_reachable"] is (f["budget_limit"] != "floor")
    finally:
        c.config_set({"dynamic_budget": False, "target_fps": 90.0})
    # SPEC.md names every key of the status reply and of its frame block
    spec = (ROOT / "protocol" / "SPEC.md").read_text()
    section = spec.split("### `status`", 1)[1].split("### ", 1)[0]
    named = set(re.findall(r"`([a-z_]+)`", section))
    assert set(codec.body_of(st)) <= named, set(codec.body_of(st)) - named
    assert set(st.frame) <= named, set(st.frame) - named
    assert set(st.services["lod"]) <= named, set(st.services["lod"]) - named
    stats_section = spec.split("### `stats`", 1)[1].split("### ", 1)[0]
    assert "`budget`" in stats_section and "`frame`" in stats_section


def test_input_event_becomes_an_action(run):
    c = run["client"]
    before = c.config_get("color_scheme").value
    c.send_input("key", "c", [1.0])  # interaction: cycle the colour scheme
    after = until(
        lambda: (lambda v: v if v != before else None)(c.config_get("color_scheme").value), 20, "the scheme to change"
    )
    assert after == "classification"
    c.config_set("color_scheme", before)


def test_hung_service_is_killed_and_restarted(run):
    c = run["client"]
    st = c.status().services["lod"]
    os.kill(st["pid"], signal.SIGSTOP)  # alive but silent: no heartbeats
    new = until(
        lambda: (lambda s: s if s["alive"] and s["pid"] != st["pid"] else None)(c.status().services["lod"]),
        30,
        "the hung lod to be replaced",
    )
    assert new["restarts"] > st["restarts"]
    with pytest.raises(ProcessLookupError):
        for _ in range(50):
            os.kill(st["pid"], 0)
            time.sleep(0.1)
    assert "hung, killing it" in (Path(run["info"].run_dir) / "pcvr.log").read_text()
