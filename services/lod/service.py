"""The lod service: the thin loop around the selection. Poses in, draw lists and load requests out.

Per new pose (only the newest one: a backlog of old poses is dropped, not answered): build the
selection request from the pose's eyes, the clouds' hierarchies and model matrices, the budget and
what render reports resident; run the selection; publish the draw list (front to back, with point
sizes) tagged with the pose's frame and timestamp (render measures pose -> draw-list latency from
it); push a load request for the wanted non-resident nodes, in priority order, whenever it changes
(and every half second, so a restarted loader hears it).

The selection itself belongs to :mod:`services.lod` (frustum + detail culling, shared budget,
dynamic budget controller). Until that package exports ``select``, :func:`simple_select` here does
frustum culling, projected-size detail culling and a shared budget in priority order.
"""
from __future__ import annotations

import heapq
import time
from types import SimpleNamespace

import numpy as np
import zmq

from protocol import messages as M
from protocol.dataset import open_dataset
from protocol.transport import drain
from services.launcher.service_base import Service, service_main

try:  # the LoD engineer's pure selection and budget controller, when they have landed
    import services.lod as _lodpkg
    _lod_select = getattr(_lodpkg, "select", None)
    if not callable(_lod_select):
        from services.lod.selection import select as _lod_select                      # type: ignore
    from services.lod.types import CloudView, Eye, SelectionRequest                 # type: ignore
except ImportError:  # pragma: no cover - depends on the tree's state
    _lod_select = None
try:
    from services.lod.budget import BudgetController                                # type: ignore
except ImportError:  # pragma: no cover
    BudgetController = None

REREQUEST_S = 0.5


def frustum_planes(clip: np.ndarray) -> np.ndarray:
    """(6, 4) inward planes of a column-vector clip matrix (Gribb-Hartmann), normalised."""
    r = clip
    planes = np.array([r[3] + r[0], r[3] - r[0], r[3] + r[1], r[3] - r[1], r[3] + r[2], r[3] - r[2]])
    return planes / np.linalg.norm(planes[:, :3], axis=1, keepdims=True)


def simple_select(clouds, pose: M.Pose, config: dict, resident: set):
    """Frustum + projected size + shared budget; returns the Selection's column names."""
    views = [np.asarray(v, np.float64).reshape(4, 4) for v in pose.views]
    projs = [np.asarray(p, np.float64).reshape(4, 4) for p in pose.projs]
    planes = [frustum_planes(p @ v) for p, v in zip(projs, views)]
    eye_pos = np.mean([np.linalg.inv(v)[:3, 3] for v in views], axis=0)
    focal = max(abs(projs[0][1, 1]) * pose.height, abs(projs[0][0, 0]) * pose.width) / 2.0
    budget, min_px = int(config.get("_budget_points", config["budget"])), float(config["min_node_px"])
    heap, per_cloud = [], []
    for ci, (nodes, model) in enumerate(clouds):
        centre = (nodes.bbox_min + nodes.bbox_max) * 0.5
        c = centre @ model[:3, :3].T + model[:3, 3]
        scale = np.cbrt(abs(np.linalg.det(model[:3, :3])))
        radius = np.linalg.norm(nodes.bbox_max - nodes.bbox_min, axis=1) * 0.5 * scale
        dist = np.linalg.norm(c - eye_pos, axis=1)
        vis = np.zeros(len(nodes), bool)
        hom = np.c_[c, np.ones(len(c))]
        for pl in planes:
            vis |= np.all(hom @ pl.T >= -radius[:, None], axis=1)
        near = np.maximum(dist - radius, 1e-3)
        px = np.where(dist <= radius, np.inf, radius * 2 * focal / near)
        spacing_px = nodes.spacing * scale * focal / np.maximum(dist, 1e-3)
        per_cloud.append((nodes, vis, px, dist, spacing_px))
        heapq.heappush(heap, (-px[0], ci, 0))
    draw, load, used = [], [], 0
    while heap:
        negpx, ci, n = heapq.heappop(heap)
        nodes, vis, px, dist, spx = per_cloud[ci]
        if not vis[n] or (n != 0 and px[n] < min_px):
            continue
        cnt = int(nodes.own_count[n])
        if used + cnt > budget:
            continue
        used += cnt
        (draw if (ci, n) in resident else load).append((ci, n, dist[n], spx[n]))
        for ch in (nodes.child_lo[n], nodes.child_hi[n]):
            if ch >= 0:
                heapq.heappush(heap, (-px[ch], ci, int(ch)))
    draw.sort(key=lambda t: t[2])
    if config["point_size"] == "fixed":
        size = lambda s: float(config["point_size_px"])
    else:
        size = lambda s: float(np.clip(s * config["point_size_px"], config["point_size_min_px"],
                                       config["point_size_max_px"]))
    return SimpleNamespace(
        draw_cloud=np.array([d[0] for d in draw], np.int32), draw_node=np.array([d[1] for d in draw], np.int64),
        draw_point_size_px=np.array([size(d[3]) for d in draw], np.float32),
        load_cloud=np.array([d[0] for d in load], np.int32), load_node=np.array([d[1] for d in load], np.int64),
        points_selected=used)


class Lod(Service):
    name = "lod"

    def __init__(self, run_dir: str):
        super().__init__(run_dir)
        self.datasets = [open_dataset(p) for p in self.info.datasets]
        self.models = [np.asarray(m, np.float64).reshape(4, 4) for m in self.info.scene.get("models", [])]
        self.models += [np.eye(4)] * (len(self.datasets) - len(self.models))
        self.sub = self.socket(zmq.SUB, connect="render_pub",
                               subscribe=(M.Pose.TYPE, M.Resident.TYPE, M.FrameStats.TYPE), hwm=50)
        self.budget = BudgetController.from_config(self.config) if BudgetController else None
        self.actions = self.socket(zmq.SUB, connect="interaction_pub", subscribe=(M.Action.TYPE,))
        self.pub = self.socket(zmq.PUB, bind="lod_pub", hwm=10)
        self.to_loader = self.socket(zmq.PUSH, connect="loader_in", hwm=50)
        self.resident: dict[str, frozenset] = {}
        self.stale: frozenset = frozenset()
        self.previous = None
        self.last_request: tuple = ()
        self.last_request_t = 0.0
        self.seq = 0
        self.stats = {"selections": 0, "select_ms": 0.0, "drawn": 0, "wanted": 0}
        self.log.info("selection: %s", "services.lod.select" if _lod_select else "built-in simple_select")

    def on_config(self, changed) -> None:
        if self.budget is not None:
            if "budget" in changed:
                self.budget.set_budget(int(self.config["budget"]))
            if "target_fps" in changed:
                self.budget.set_target_fps(float(self.config["target_fps"]))
            self.budget.enabled = bool(self.config["dynamic_budget"])

    def budget_points(self) -> int:
        return int(self.config["budget"]) if self.budget is None or not self.budget.enabled else self.budget.budget

    def select(self, pose: M.Pose):
        scheme = self.config["color_scheme"]
        res = self.resident.get(scheme, frozenset())
        if _lod_select is None:
            return simple_select(list(zip([d.nodes for d in self.datasets], self.models)), pose,
                                 {**self.config, "_budget_points": self.budget_points()}, res)
        eyes = [Eye(view=np.asarray(v, np.float64).reshape(4, 4), proj=np.asarray(p, np.float64).reshape(4, 4),
                    viewport=(pose.width, pose.height)) for v, p in zip(pose.views, pose.projs)]
        clouds = [CloudView(i, d.nodes, self.models[i]) for i, d in enumerate(self.datasets)]
        req = SelectionRequest.from_config(self.config, clouds, eyes, resident=res, previous=self.previous,
                                           budget_points=self.budget_points())
        sel = _lod_select(req)
        self.previous = sel
        return sel

    def answer(self, env, pose: M.Pose) -> None:
        t0 = time.perf_counter()
        sel = self.select(pose)
        ms = (time.perf_counter() - t0) * 1e3
        dc = np.asarray(sel.draw_cloud, np.int32)
        dn = np.asarray(sel.draw_node, np.int32)
        sizes = np.asarray(sel.draw_point_size_px, np.float32)
        pts = int(sum(int(self.datasets[c].nodes.own_count[n]) for c, n in zip(dc.tolist(), dn.tolist())))
        self.send(self.pub, M.DrawList(pose.frame, env.ts, dc.tobytes(), dn.tobytes(), sizes.tobytes(),
                                       self.config["color_scheme"], self.budget_points(), pts))
        lc, ln = np.asarray(sel.load_cloud, np.int32), np.asarray(sel.load_node, np.int32)
        if self.stale:      # drawn in an old colour scheme: load again in this one, after the holes
            again = [(c, n) for c, n in zip(dc.tolist(), dn.tolist()) if (c, n) in self.stale]
            if again:
                lc = np.r_[lc, np.array([a[0] for a in again], np.int32)]
                ln = np.r_[ln, np.array([a[1] for a in again], np.int32)]
        key = (self.config["color_scheme"], lc.tobytes(), ln.tobytes())
        now = time.monotonic()
        # an empty request too, once: it cancels what the loader still has queued
        if key != self.last_request or (len(lc) and now - self.last_request_t > REREQUEST_S):
            self.seq += 1
            self.send(self.to_loader, M.LoadRequest(self.seq, lc.tobytes(), ln.tobytes(), self.config["color_scheme"]))
            self.last_request, self.last_request_t = key, now
        self.stats.update(selections=self.stats["selections"] + 1, select_ms=ms, drawn=len(dn), wanted=len(ln),
                          budget=self.budget_points(), points_drawn=pts)

    def run(self) -> None:
        poller = zmq.Poller()
        poller.register(self.sub, zmq.POLLIN)
        poller.register(self.control, zmq.POLLIN)
        last_state = ""
        last_pose = -1e9
        while not self.stopping:
            self.poll_control()
            for env in drain(self.actions):
                msg = M.decode(env)
                if isinstance(msg, M.Action) and msg.name == "cloud_transform":
                    c = int(msg.args.get("cloud", 0))
                    if 0 <= c < len(self.models):
                        self.models[c] = np.asarray(msg.args["matrix"], np.float64).reshape(4, 4)
                        # in the heartbeat: which model matrix culls the cloud now (tests, status)
                        self.stats["transforms"] = self.stats.get("transforms", 0) + 1
                        self.stats[f"model_{c}"] = self.models[c].ravel().tolist()
            newest = None
            for env in drain(self.sub, on_error=lambda e: self.log.warning("bad message: %s", e)):
                msg = M.decode(env)
                if isinstance(msg, M.Pose):
                    newest = (env, msg)
                elif isinstance(msg, M.FrameStats):
                    if self.budget is not None and self.budget.enabled:
                        self.budget.update(float(msg.wall_ms), int(msg.points))
                elif isinstance(msg, M.Resident):
                    c, n = M.split_keys(M.arr(msg.keys, np.uint64))
                    sc, sn = M.split_keys(M.arr(msg.stale, np.uint64))
                    current = frozenset(zip(c.tolist(), n.tolist()))
                    self.stale = frozenset(zip(sc.tolist(), sn.tolist()))
                    # drawable = resident in any scheme: a scheme switch recolours, it never empties the view
                    self.resident = {msg.scheme: current | self.stale}
            now = time.monotonic()
            if newest is not None:
                self.answer(*newest)
                last_pose = now
            s = self.stats
            line = (f"selecting: {s['drawn']} nodes drawn, {s['wanted']} wanted, budget {s.get('budget', 0)}, "
                    f"{s['select_ms']:.1f} ms" if now - last_pose < 1.0 else "waiting for poses")
            if line.split(":")[0] != last_state:
                last_state = line.split(":")[0]
                self.log.info("%s", line)
            self.beat(line, dict(s))
            if newest is None:
                poller.poll(20)


if __name__ == "__main__":
    raise SystemExit(service_main(Lod))
