"""The lod service: its request building (pose eyes, depth range, resident mapping) and the service
itself as a real process on real sockets, with the test playing launcher, render and loader."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zmq

from protocol import codec
from protocol import messages as M
from protocol.addresses import CONFIG_FILE, RunInfo, make_addresses
from protocol.config import defaults
from protocol.dataset import NodeTable, open_dataset
from services.lod import CloudView, Eye, SelectionRequest, select
from services.lod.service import depth_range_of, pose_eyes, resident_mapping
from services.render.hmd.optics import VIVE, eye_offset, head_matrix, look_at_angles, projection
from services.render.pipeline.views import perspective
from services.runtime.transport import recv, send, send_envelope

ROOT = Path(__file__).resolve().parents[3]


def tree() -> NodeTable:
    # root [0,100]^2 split at x=50 into two leaves
    lo = np.array([[0, 0, 0], [0, 0, 0], [50, 0, 0]], float)
    hi = np.array([[100, 100, 10], [50, 100, 10], [100, 100, 10]], float)
    return NodeTable(
        parent=np.array([-1, 0, 0]),
        child_lo=np.array([1, -1, -1]),
        child_hi=np.array([2, -1, -1]),
        depth=np.array([0, 1, 1]),
        split_axis=np.array([0, -1, -1]),
        split_value=np.array([50.0, np.nan, np.nan]),
        bbox_min=lo,
        bbox_max=hi,
        own_count=np.array([100, 1000, 1000]),
        subtree_count=np.array([2100, 1000, 1000]),
        spacing=np.array([5.0, 1.0, 1.0]),
        file=np.zeros(3, int),
        batch=np.arange(3),
    )


def pose(position, yaw, pitch, frame=1, size=(162, 180)) -> M.Pose:
    """What render publishes (services.render.viewer.eye_views): OpenGL projections."""
    head = head_matrix(position, yaw, pitch)
    views = [np.linalg.inv(head @ eye_offset(e, VIVE.ipd)).ravel().tolist() for e in (0, 1)]
    projs = [projection(VIVE.tangents[e]).ravel().tolist() for e in (0, 1)]
    return M.Pose(frame, 0.0, head.ravel().tolist(), views, projs, [list(t) for t in VIVE.tangents], *size)


def _select(nodes, p, config=None, resident=frozenset()):
    cfg = config or defaults()
    return select(SelectionRequest.from_config(cfg, [CloudView(0, nodes)], pose_eyes(p), resident=resident))


def test_pose_projections_are_opengl_and_reverse_z_is_detected():
    p = pose([25, -30, 20], 0.0, -20.0)
    assert [e.depth_range for e in pose_eyes(p)] == ["neg_one_to_one"] * 2
    rz = perspective(*VIVE.tangents[0], 0.05)  # the pipeline's infinite reverse-Z
    assert depth_range_of(rz) == "zero_to_one" and depth_range_of(projection(VIVE.tangents[0])) == "neg_one_to_one"


def test_selection_from_the_pose_equals_the_one_from_the_pipelines_reverse_z_frusta(terrain):
    """The culling frustum lod builds from a pose is the one render draws with."""
    p = pose([1500.0, 1200.0, 40.0], 20.0, -15.0, size=(1080, 1200))
    eyes_rz = tuple(
        Eye(e.view, perspective(*VIVE.tangents[i], 0.05), e.viewport, "zero_to_one") for i, e in enumerate(pose_eyes(p))
    )
    everything = {0: np.arange(len(terrain))}

    def sel(eyes):
        return select(SelectionRequest.from_config(defaults(), [CloudView(0, terrain)], eyes, resident=everything))

    a, b = sel(pose_eyes(p)), sel(eyes_rz)
    assert len(a.draw_node) > 10
    assert a.draw_node.tolist() == b.draw_node.tolist() and a.points_selected == b.points_selected


def test_resident_mapping_from_keys():
    keys = M.node_keys(np.array([1, 0, 1, 0]), np.array([7, 3, 2, 9]))
    m = resident_mapping(keys)
    assert set(m) == {0, 1} and m[0].tolist() == [3, 9] and m[1].tolist() == [2, 7]
    assert all(type(k) is int and v.dtype == np.int64 for k, v in m.items())
    assert resident_mapping(np.zeros(0, np.uint64)) == {}


def test_looking_at_the_left_half_selects_it_and_splits_resident():
    p = pose([25, -30, 20], 0.0, -20.0)  # looking north over the left half
    sel = _select(tree(), p, resident=resident_mapping(M.node_keys([0], [0])))
    assert sel.draw_node.tolist() == [0]
    assert 1 in sel.load_node.tolist()


def test_budget_and_frustum():
    sel = _select(tree(), pose([25, -30, 20], 0.0, -20.0), dict(defaults(), budget=500))
    assert sel.load_node.tolist() == [0] and sel.points_selected == 100  # leaves do not fit
    behind = _select(tree(), pose([50, -30, 20], 180.0, 0.0))
    assert len(behind.draw_node) == 0 and len(behind.load_node) == 0


# ---- the service as a process ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from services.loader.build import build_dataset

    out = tmp_path_factory.mktemp("data") / "autzen.pcvr"
    build_dataset([str(ROOT / "data" / "autzen_trim.laz")], str(out), leaf_size=3000)
    return str(out)


class Peers:
    """The launcher's, render's and loader's ends of the lod service's sockets."""

    def __init__(self, info: RunInfo):
        ctx = zmq.Context.instance()
        a = info.addresses
        self.control = ctx.socket(zmq.PUB)
        self.control.bind(a["control"])
        self.launcher_in = ctx.socket(zmq.PULL)
        self.launcher_in.bind(a["launcher_in"])
        self.render_pub = ctx.socket(zmq.PUB)
        self.render_pub.bind(a["render_pub"])
        self.loader_in = ctx.socket(zmq.PULL)
        self.loader_in.bind(a["loader_in"])
        ctx.socket(zmq.PUB).bind(a["interaction_pub"])
        self.lists = ctx.socket(zmq.SUB)
        self.lists.setsockopt(zmq.SUBSCRIBE, M.DrawList.TYPE.encode())
        self.lists.connect(a["lod_pub"])
        self.frame = 0
        self.config_seq = 0
        self.config_msg = None
        self.config_t = 0.0
        self.stats_sent = 0
        self.heartbeat = None

    def send(self, sock, msg):
        send(sock, msg, sender="test")

    def set_config(self, **values):
        """As the launcher: a new seq on a change, the same message again every so often."""
        self.config_seq += 1
        self.values = dict(self.values, **values)
        self.config_msg = M.Config(dict(defaults(), **self.values), self.config_seq, list(values))
        self.send(self.control, self.config_msg)
        self.config_t = time.monotonic()

    def step(self, p: M.Pose, wall_ms: float | None, timeout: float = 5.0, vsync_ms: float = 0.0):
        """One frame as render does it: publish the pose, wait for its draw list, publish the frame's stats."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.config_msg is not None and time.monotonic() - self.config_t > 0.3:
                self.send(self.control, self.config_msg)
                self.config_t = time.monotonic()
            self.frame += 1
            self.send(self.render_pub, M.Pose(self.frame, 0.0, p.head, p.views, p.projs, p.tangents, p.width, p.height))
            t_end = time.monotonic() + 0.2
            while time.monotonic() < t_end:
                if self.lists.poll(20):
                    env = recv(self.lists)
                    dl = codec.decode(env)
                    if dl.frame == self.frame:
                        if wall_ms is not None:
                            self.send(
                                self.render_pub,
                                M.FrameStats(
                                    self.frame,
                                    1.0,
                                    1.0,
                                    wall_ms,
                                    0,
                                    0,
                                    wall_ms,
                                    0,
                                    dl.points,
                                    0,
                                    0,
                                    draw_list_frame=dl.frame,
                                    vsync_ms=vsync_ms,
                                ),
                            )
                            self.stats_sent += 1
                        self.drain_heartbeats()
                        return dl
            self.drain_heartbeats()
        raise AssertionError("no draw list")

    def drain_heartbeats(self):
        while self.launcher_in.poll(0):
            env = recv(self.launcher_in)
            if env and env.type == M.Heartbeat.TYPE:
                self.heartbeat = codec.decode(env)

    def counters(self, timeout: float = 5.0) -> dict:
        """The lod heartbeat's counters once every frame_stats sent so far is in them."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.drain_heartbeats()
            if self.heartbeat is not None and self.heartbeat.counters.get("budget_frames") == self.stats_sent:
                return self.heartbeat.counters
            time.sleep(0.05)
        raise AssertionError(f"no heartbeat with {self.stats_sent} frames: {self.heartbeat}")

    def load_requests(self):
        out = []
        while self.loader_in.poll(0):
            env = recv(self.loader_in)
            if env and env.type == M.LoadRequest.TYPE:
                out.append(codec.decode(env))
        return out

    def last_load_request(self, settle: float = 0.3, timeout: float = 10.0):
        """The newest load request once lod has been quiet for ``settle`` s (it sends them on its
        own schedule, so one may still be on its way when a draw list arrives)."""
        last, deadline = None, time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.loader_in.poll(int(settle * 1000)):
                env = recv(self.loader_in)
                if env and env.type == M.LoadRequest.TYPE:
                    last = codec.decode(env)
            elif last is not None:
                return last
        raise AssertionError("lod sent no load request")


@pytest.fixture
def lod(dataset, tmp_path):
    info = RunInfo(
        "t", str(tmp_path), make_addresses(tmp_path), [dataset], f"pcvr_lodtest{os.getpid()}_", launcher_pid=os.getpid()
    )
    info.write()
    values = {"dynamic_budget": True, "target_fps": 20.0, "budget": 20_000}
    (tmp_path / CONFIG_FILE).write_text(json.dumps(values))
    peers = Peers(info)
    peers.values = values
    proc = subprocess.Popen([sys.executable, "-m", "services.lod.service", "--run-dir", str(tmp_path)], cwd=ROOT)
    with open_dataset(dataset) as ds:
        lo, hi = ds.nodes.bbox_min[0], ds.nodes.bbox_max[0]
    c, ext = (lo + hi) / 2, float((hi - lo).max())
    eye = [c[0], lo[1] - 0.35 * ext, hi[2] + 0.35 * ext]
    peers.pose = pose(eye, *look_at_angles(eye, c))
    try:
        yield peers
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        zmq.Context.instance().destroy(linger=0)


def _resident_everything(peers, dataset, stale_nodes=()):
    with open_dataset(dataset) as ds:
        n = np.arange(len(ds.nodes))
    stale = np.isin(n, stale_nodes)
    peers.send(
        peers.render_pub,
        M.Resident(
            peers.frame,
            M.node_keys(np.zeros((~stale).sum()), n[~stale]).tobytes(),
            "rgb",
            M.node_keys(np.zeros(stale.sum()), n[stale]).tobytes(),
        ),
    )


def test_dynamic_budget_rises_with_headroom_cuts_when_late_and_is_in_the_status(lod, dataset):
    lod.step(lod.pose, None, timeout=30)  # the process is up and answering
    _resident_everything(lod, dataset)
    budgets = [lod.step(lod.pose, 20.0).budget for _ in range(40)]  # 20 ms against 50 ms: headroom
    assert budgets[0] >= 20_000 and budgets[-1] > 2 * budgets[0]
    assert all(b >= a for a, b in zip(budgets, budgets[1:]))
    high = budgets[-1]
    late = [lod.step(lod.pose, 150.0).budget for _ in range(8)]  # 3x late: cut hard, from the second
    assert min(late) < 0.5 * high and late[-1] >= 20_000
    hb = lod.counters()  # what `pcvr api status` shows
    assert hb["dynamic_budget"] is True and hb["target_fps"] == 20.0 and hb["target_ms"] == pytest.approx(50.0)
    assert hb["frame_ms"] == 150.0 and hb["late_frames"] >= 6 and hb["budget_cuts"] >= 1
    assert hb["budget"] < high and hb["points_drawn"] > 0
    with open_dataset(dataset) as ds:
        root_points = int(ds.nodes.own_count[ds.nodes.parent < 0].sum())
    assert hb["budget_floor"] == root_points  # the floor is the root in view, not a constant
    for _ in range(40):
        lod.step(lod.pose, 150.0)  # late at any budget: down to the floor, and out of reach
    hb = lod.counters()
    assert hb["budget"] == root_points and hb["budget_limit"] == "floor" and hb["target_reachable"] is False
    assert "out of reach" in hb["budget_limit_reason"]

    lod.set_config(dynamic_budget=False, budget=33_000)  # off: the configured budget, fixed
    deadline = time.monotonic() + 10
    while lod.step(lod.pose, 150.0).budget != 33_000:
        assert time.monotonic() < deadline, "the fixed budget was not applied"
    assert {lod.step(lod.pose, 5.0).budget for _ in range(10)} == {33_000}
    lod.step(lod.pose, 7.0)
    hb = lod.counters()
    assert hb["dynamic_budget"] is False and hb["frame_ms"] == 7.0 and hb["budget"] == 33_000
    lod.set_config(dynamic_budget=True, target_fps=40.0)  # on again: from the configured budget
    deadline = time.monotonic() + 10
    while lod.step(lod.pose, 10.0) and lod.counters().get("target_fps") != 40.0:
        assert time.monotonic() < deadline, "target_fps was not applied"
    assert lod.counters()["dynamic_budget"] is True and lod.step(lod.pose, 10.0).budget >= 33_000
    assert lod.counters()["setpoint_ms"] == pytest.approx(0.97 * 25.0)  # no vsync known: 3 % under the target
    lod.step(lod.pose, 10.0, vsync_ms=1000 / 90)  # 25 ms lies 25 % before the 3rd vsync of 90 Hz
    assert lod.counters()["setpoint_ms"] == pytest.approx(25.0)


def test_resident_and_stale_nodes_are_drawn_and_stale_ones_requested_again(lod, dataset):
    lod.set_config(dynamic_budget=False, budget=60_000)
    first = lod.step(lod.pose, None, timeout=30)
    deadline = time.monotonic() + 10
    while first.budget != 60_000:
        first = lod.step(lod.pose, None)
        assert time.monotonic() < deadline, "the config was not applied"
    assert len(first.nodes) == 0  # nothing is resident yet
    assert lod.last_load_request().nodes.tolist() == [0]  # the root first
    _resident_everything(lod, dataset)
    while len((dl := lod.step(lod.pose, None)).nodes) < 10:
        assert time.monotonic() < deadline, "resident nodes were not drawn"
    drawn = dl.nodes
    assert 0.9 * 60_000 <= dl.points <= 60_000 and dl.budget == 60_000
    assert lod.last_load_request().nodes.tolist() == []  # all there: the queue cancelled
    stale = drawn[[1, 5]]  # now only in another colour scheme
    _resident_everything(lod, dataset, stale_nodes=stale)
    for _ in range(3):
        dl = lod.step(lod.pose, None)
    assert dl.nodes.tolist() == drawn.tolist()  # still drawn: the view never empties
    req = lod.last_load_request()
    assert sorted(req.nodes.tolist()) == sorted(stale.tolist())  # and requested again


def test_malformed_messages_are_skipped_and_lod_keeps_answering(lod, dataset):
    """A pose without its projections (ProtocolError), a resident list whose uint64 keys are cut
    (a cut array), a frame_stats with a string for a number and one with a NaN frame time:
    the same lod process skips them and keeps answering with a finite budget."""
    from protocol.envelope import make

    lod.step(lod.pose, None, timeout=30)  # the process is up and answering
    p = lod.pose
    send_envelope(lod.render_pub, make("pose", {"frame": 10**6, "t_display": 0.0, "head": p.head, "views": p.views}))
    send_envelope(lod.render_pub, make("resident", {"frame": 1, "keys": b"\1" * 12}))
    send_envelope(
        lod.render_pub,
        make("frame_stats", {**codec.body_of(M.FrameStats(1, 1, 1, 5.0, 0, 0, 0, 0, 0, 0, 0)), "wall_ms": "slow"}),
    )
    send_envelope(
        lod.render_pub, codec.envelope(M.FrameStats(1, 1, 1, float("nan"), 0, 0, 0, 0, 0, 0, 0), sender="test")
    )
    time.sleep(0.3)
    _resident_everything(lod, dataset)
    budgets = [lod.step(lod.pose, 20.0).budget for _ in range(5)]
    assert all(b >= 20_000 for b in budgets)
    hb = lod.counters()
    assert hb["frame_ms"] == 20.0 and hb["budget"] >= 20_000 and hb["frame_ms_avg"] == hb["frame_ms_avg"]


def test_unreadable_nodes_are_not_requested_again_and_their_children_are(lod, dataset):
    """The loader's nodes_unreadable (render relays it on render_pub): lod stops asking for the
    root, asks for its children instead, draws them once resident, and counts it in status."""
    lod.set_config(dynamic_budget=False, budget=60_000)
    lod.step(lod.pose, None, timeout=30)
    assert lod.last_load_request().nodes.tolist() == [0]  # the root first, and nothing below it
    lod.send(lod.render_pub, M.NodesUnreadable(np.array([0], np.int32), np.array([0], np.int32)))
    with open_dataset(dataset) as ds:
        kids = {int(ds.nodes.child_lo[0]), int(ds.nodes.child_hi[0])}
    deadline = time.monotonic() + 10
    while True:
        lod.step(lod.pose, None)
        req = lod.last_load_request()
        if 0 not in req.nodes.tolist():
            break
        assert time.monotonic() < deadline, "lod kept asking for the unreadable root"
    assert set(req.nodes.tolist()) == kids
    lod.send(
        lod.render_pub,
        M.Resident(lod.frame, M.node_keys(np.zeros(len(kids)), sorted(kids)), "rgb", np.zeros(0, np.uint64)),
    )
    while not kids <= set((dl := lod.step(lod.pose, None)).nodes.tolist()):
        assert time.monotonic() < deadline, "the children were not drawn"
    assert 0 not in dl.nodes.tolist() and 0 not in lod.last_load_request().nodes.tolist()
    lod.step(lod.pose, None)
    assert lod.heartbeat.counters["unavailable_nodes"] == 1


def test_a_restarted_lod_resumes_the_budget_of_the_draw_list_render_draws(lod):
    """Render's frame stats carry the budget of the list it draws; until this lod process has sent
    a list of its own that is its predecessor's, and the new process starts from it, not from the
    configured 20k (which would make render draw far more, or fewer, points than it could hold)."""
    p, deadline, dl = lod.pose, time.monotonic() + 30, None
    while dl is None:
        assert time.monotonic() < deadline, "no draw list"
        lod.frame += 1
        lod.send(lod.render_pub, M.FrameStats(lod.frame, 1.0, 1.0, 30.0, 0, 0, 30.0, 0, 5_000, 1, 0, budget=7_777))
        lod.send(lod.render_pub, M.Pose(lod.frame, 0.0, p.head, p.views, p.projs, p.tangents, p.width, p.height))
        if lod.lists.poll(200):
            dl = codec.decode(recv(lod.lists))
    assert dl.budget == 7_777
    lod.send(lod.render_pub, M.FrameStats(lod.frame, 1.0, 1.0, 30.0, 0, 0, 30.0, 0, 5_000, 1, 0, budget=99_999))
    later = [lod.step(p, 30.0).budget for _ in range(3)]  # its own list now: render's budget is not taken again
    assert all(abs(b - 7_777) < 1_000 for b in later), later
