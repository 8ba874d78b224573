"""The render service: the 90 Hz frame loop and nothing else.

One frame: wait for the HMD's poses (the only wait), publish the pose, drain every socket without
blocking (draw lists, node-ready announcements, config, commands, actions), copy ready slots from
shared memory to the GPU within the per-frame upload budget (and release the slots to the
loader), draw the resident part of the newest draw list (a node whose data is missing is simply
not drawn; its ancestors are, because lod selects whole subtrees top-down), submit, publish frame
stats. Nothing in the loop waits on a disk, a socket or another process: if lod or the loader
dies, render keeps drawing what is resident until they are back.

The service holds the sockets, the loop and one handler per message kind; the state is in the
parts it holds, each owning its own: the renderer (:mod:`services.render.point_renderer`, chosen
by the run option ``pipeline``), the viewer's place (:mod:`services.render.viewer`), what is on the
GPU (:mod:`services.render.residency`), the announced nodes and their uploads
(:mod:`services.render.node_uploads`), the clouds' model matrices
(:mod:`services.render.cloud_models`) and what is drawn over them
(:mod:`services.render.scene_overlay`).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np
import zmq

from protocol import api as A
from protocol import codec
from protocol import messages as M
from protocol.shm import Pool, PoolSpec
from services.render.cloud_models import CloudModels
from services.render.hmd import open_hmd
from services.render.hud import HudText, dataset_unit
from services.render.node_uploads import NodeUploader
from services.render.point_renderer import EyeView, HudRenderer, NodeDraws, PointRenderer
from services.render.residency import Residency
from services.render.scene_overlay import SceneOverlay
from services.render.viewer import Viewer, eye_views
from services.runtime.gc_pauses import GcPauses
from services.runtime.service import Service, service_main
from services.runtime.transport import receive


def make_renderer(
    ctx, size, config, capacity: int, which: str = "auto", scene: dict | None = None, eyes: int = 2
) -> PointRenderer:
    """The renderer the run option ``pipeline`` names, configured: ``auto`` the multi-pass
    pipeline, ``simple`` the bare GL_POINTS pass (which takes its elevation ramp from the
    ``scene`` box). Each is imported only when chosen; an import error is an error."""
    if which == "auto":
        from services.render.pipeline import PointPipeline

        renderer = PointPipeline(ctx, size, config, capacity, eyes=eyes)
        renderer.configure(config)
        return renderer
    if which == "simple":
        from services.render.simple_points import SimplePointPass

        simple = SimplePointPass(ctx, size, config, capacity)
        simple.configure(config)
        if scene and scene.get("bbox_min"):
            simple.set_zrange(scene["bbox_min"][2], scene["bbox_max"][2])
        return simple
    raise ValueError(f"the pipeline option is auto or simple, not {which!r}")


@dataclass
class NewestDrawList:
    """lod's newest draw list: every frame draws its resident part until the next one arrives."""

    keys: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    sizes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    counts: np.ndarray | None = None  # points to draw per node (None: every node whole)
    frame: int = -1  # the pose frame it answers
    budget: int = -1  # the point budget lod selected it under
    lod_answer_ms: float = -1.0  # pose sent -> list sent, for a list that came this frame
    pose_ts: float | None = None  # the pose it answers, for a list that came this frame


class Render(Service):
    name = "render"

    def __init__(self, run_dir: str):
        super().__init__(run_dir)
        opts = self.info.options
        self.hmd = open_hmd(
            self.info.hmd,
            scale=float(opts.get("scale", 0.15)),
            scene=self.info.scene,
            path=opts.get("path"),
            speed=float(opts.get("speed", 1.0)),
            window=opts.get("window"),
        )
        self.eyes = int(getattr(self.hmd, "eye_count", 2))
        import moderngl

        if hasattr(self.hmd, "make_context"):  # desktop: the window's context
            self.ctx = self.hmd.make_context()
        else:  # headless EGL (simulated; openvr submits textures)
            self.ctx = moderngl.create_standalone_context(backend="egl", require=450)
        capacity = int(self.config["gpu_memory_points"])
        self.renderer = make_renderer(
            self.ctx,
            self.hmd.size,
            self.config,
            capacity,
            str(opts.get("pipeline", "auto")),
            self.info.scene,
            self.eyes,
        )
        # the desktop backends' heads-up display (config ``hud``), where the renderer draws one
        self.hud = HudText(dataset_unit(self.info.datasets)) if getattr(self.hmd, "has_window", False) else None
        if not isinstance(self.renderer, HudRenderer):
            self.hud = None
        self.pool = Pool.attach(PoolSpec.from_dict(self.info.pool))
        self.residency = Residency(self.renderer)
        self.clouds = CloudModels(self.info.scene.get("models", []), self.renderer, self.residency, self.log)
        self.overlay = SceneOverlay(self.renderer, self.log)
        self.uploads = NodeUploader(self.pool, self.renderer, self.residency, self.clouds, capacity, self.log)
        self.gc = GcPauses()  # frozen when the loop starts: services.runtime.gc_pauses
        self.answer_requests(
            {A.ScreenshotRequest: self.on_screenshot, A.PoseSet: self.on_pose_set, A.PathPlay: self.on_path_play}
        )
        self.pub = self.socket(zmq.PUB, bind="render_pub", hwm=20)
        self.inbox = self.socket(zmq.PULL, bind="render_in", hwm=10000)
        self.lists = self.socket(zmq.SUB, connect="lod_pub", subscribe=(M.DrawList.TYPE,), hwm=10)
        self.interaction_sub = self.socket(
            zmq.SUB, connect="interaction_pub", subscribe=(M.RigMove.TYPE, M.CloudModel.TYPE, M.Overlay.TYPE)
        )
        self.to_loader = self.socket(zmq.PUSH, connect="loader_in", hwm=1000)
        self.instance = f"{os.getpid()}"
        self.send(self.to_loader, M.RenderHello(self.instance))
        self.draw_list = NewestDrawList()
        # a restarted render: the viewer where the dead one left them (rig, simulated pose or path)
        self.viewer = Viewer(self.hmd, self.info.hmd, run_dir, opts, self.log)
        self.frame = 0
        self.fps = 0.0
        self._points_drawn = 0
        self.log.info(
            "%s HMD, %d eye%s of %dx%d (scale %.2f), %s, pool %s",
            self.info.hmd,
            self.eyes,
            "s" if self.eyes > 1 else "",
            *self.hmd.size,
            float(opts.get("scale", 0.15)),
            self.renderer.name,
            self.pool.spec.name,
        )

    def on_config(self, changed):
        notes = self.renderer.configure(self.config)
        self.log.info("config changed: %s%s", ", ".join(changed), f" ({'; '.join(notes)})" if notes else "")

    # ---- the API requests render answers (the eye images, the simulated head) -------------------
    def on_screenshot(self, msg: A.ScreenshotRequest) -> A.EyeImage:
        # a mono view is both eyes' image
        img = self.renderer.read_eye(min(("left", "right").index(msg.eye), self.eyes - 1))
        return A.EyeImage(img.shape[1], img.shape[0], self.frame, img.tobytes())

    def on_pose_set(self, msg: A.PoseSet) -> A.PoseSetReply:
        return A.PoseSetReply(**self.viewer.pose_set(msg.position, msg.yaw, msg.pitch))

    def on_path_play(self, msg: A.PathPlay) -> A.PathPlayReply:
        return codec.from_body(A.PathPlayReply, self.viewer.path_play(msg.path, msg.speed, msg.loop, msg.keys))

    # ---- interaction's actions and overlay ---------------------------------------------------
    def on_rig_move(self, env, msg: M.RigMove) -> None:
        self.viewer.navigate(msg)

    def on_cloud_model(self, env, msg: M.CloudModel) -> None:
        if self.clouds.transform(msg.cloud, np.array(msg.matrix)):
            self.overlay.clouds_moved()  # picked points move with their cloud

    def on_overlay(self, env, msg: M.Overlay) -> None:
        self.overlay.received(msg)

    # ---- lod's draw lists --------------------------------------------------------------------
    def on_draw_list(self, env, msg: M.DrawList) -> None:
        try:
            c, n, sizes = msg.clouds, msg.nodes, msg.sizes
            if not len(c) == len(n) == len(sizes):
                raise ValueError(f"{len(c)} clouds, {len(n)} nodes, {len(sizes)} sizes")
            keys = M.node_keys(c, n).astype(np.int64)
            counts = np.asarray(msg.counts, np.int64) if msg.counts is not None and len(msg.counts) else None
            if counts is not None and len(counts) != len(n):
                raise ValueError(f"{len(n)} nodes, {len(counts)} counts")
        except (ValueError, TypeError) as exc:
            self.log.warning("skipped a malformed 'draw_list' message from %s: %s", env.sender or "?", exc)
            return
        d = self.draw_list
        d.keys, d.sizes, d.counts = keys, sizes, counts
        d.frame, d.budget = msg.frame, int(msg.budget)
        d.lod_answer_ms = (env.ts - msg.pose_ts) * 1e3
        d.pose_ts = msg.pose_ts

    # ---- the loader's announcements ------------------------------------------------------------
    def on_node_ready(self, env, msg: M.NodeReady) -> None:
        self.uploads.announced(msg)

    def on_loader_hello(self, env, msg: M.LoaderHello) -> None:
        self.uploads.loader_started(msg.epoch)

    # ---- one frame's phases -------------------------------------------------------------------
    def drain_sockets(self) -> float:
        """Returns the pose -> draw-list latency in ms when a new draw list arrived, else -1."""
        self.poll_control()
        for env, msg in receive(self.interaction_sub, self.log):
            if isinstance(msg, M.Overlay):
                self.on_overlay(env, msg)
            elif isinstance(msg, M.RigMove):
                self.on_rig_move(env, msg)
            elif isinstance(msg, M.CloudModel):
                self.on_cloud_model(env, msg)
        self.overlay.update(self.clouds)
        self.draw_list.lod_answer_ms, self.draw_list.pose_ts = -1.0, None
        for env, msg in receive(self.lists, self.log):
            if isinstance(msg, M.DrawList):
                self.on_draw_list(env, msg)
        pose_ts = self.draw_list.pose_ts
        latency = -1.0 if pose_ts is None else (time.monotonic() - pose_ts) * 1e3
        for env, msg in receive(self.inbox, self.log):
            if isinstance(msg, M.NodeReady):
                self.on_node_ready(env, msg)
            elif isinstance(msg, M.LoaderHello):
                self.on_loader_hello(env, msg)
            elif isinstance(msg, M.NodesUnreadable):  # lod's news: relayed as it came (SPEC.md)
                self.send(self.pub, msg)
        return latency

    def upload_nodes(self) -> tuple[int, int]:
        """Nodes and points uploaded this frame; their slots go back to the loader."""
        done, pts, released = self.uploads.upload(
            int(self.config["upload_budget"]), int(self.config["gpu_memory_points"]), self.draw_list.keys, self.frame
        )
        if released:
            self.send(self.to_loader, M.SlotRelease(self.uploads.loader_epoch or 0, released))
        return done, pts

    # ---- the loop -----------------------------------------------------------------------------
    def run(self) -> None:
        last_fps_t, last_fps_frame = time.monotonic(), 0
        self.log.info("froze %d objects out of the garbage collector's reach", self.gc.freeze())
        while not self.stopping:
            fp = self.hmd.wait_poses()
            c0, t0 = time.thread_time(), time.perf_counter()
            self.frame += 1
            head = self.viewer.place_head(fp.head)
            self.overlay.show_pointers(getattr(fp, "pointers", ()), self.viewer.ray)  # controllers, through the rig
            views, projs, tans = eye_views(self.hmd, head, self.eyes)
            w, h = self.hmd.size  # a window's follows its resizes
            if (w, h) != tuple(self.renderer.eye_size):
                self.renderer.resize((w, h))
            self.send(
                self.pub,
                M.Pose(
                    self.frame,
                    fp.t_display,
                    head.ravel().tolist(),
                    [v.ravel().tolist() for v in views],
                    [p.ravel().tolist() for p in projs],
                    [list(t) for t in tans],
                    w,
                    h,
                ),
            )
            for src, kind, code, value in self.hmd.poll_input():
                self.send(self.pub, M.InputEvent(src, kind, code, self.viewer.event_value(kind, value)))
            latency = self.drain_sockets()
            t1 = time.perf_counter()
            uploads, upload_pts = self.upload_nodes()
            t2 = time.perf_counter()
            c2 = time.thread_time()
            d = self.draw_list
            keys, sizes, counts = self.residency.drawable(d.keys, d.sizes, self.frame, d.counts)
            eyes = [
                EyeView(views[e], self.renderer.eye_projection(tans[e], projs[e]), self.hmd.hidden_mesh(e))
                for e in range(self.eyes)
            ]
            if self.hud is not None:
                lines = self.hud.update(
                    time.monotonic(),
                    bool(self.config.get("hud", True)),
                    fps=self.fps,
                    size=(w, h),
                    points=self._points_drawn,
                    budget=self.draw_list.budget,
                    dynamic=bool(self.config.get("dynamic_budget", True)),
                    scheme=str(self.config["color_scheme"]),
                )
                if lines is not None:
                    self.renderer.set_hud(lines)
            draws = NodeDraws(
                np.asarray(keys, np.int64),
                np.asarray(sizes, np.float32),
                np.asarray(counts, np.int64) if counts is not None else None,
            )
            timings = self.renderer.render(eyes, draws)
            t3 = time.perf_counter()
            self._log_point_path()
            self._points_drawn = int(timings.get("points", 0))
            self.hmd.submit(self.renderer, self.ctx)
            t4 = time.perf_counter()
            c4 = time.thread_time()
            res = self.residency
            if res.report_due(self.frame):
                scheme = self.config["color_scheme"]
                self.send(self.pub, M.Resident(self.frame, res.keys_in(scheme), scheme, res.keys_not_in(scheme)))
                res.reported(self.frame)
            cpu_ms = (time.thread_time() - c0) * 1e3
            gpu = timings.get("gpu_ms")
            d = self.draw_list
            self.send(
                self.pub,
                M.FrameStats(
                    self.frame,
                    cpu_ms,
                    float(gpu) if gpu is not None else (t4 - t3) * 1e3,
                    (t4 - t0) * 1e3,
                    (t1 - t0) * 1e3,
                    (t2 - t1) * 1e3,
                    (t3 - t2) * 1e3,
                    (t4 - t3) * 1e3,
                    int(timings.get("points", 0)),
                    int(timings.get("nodes", len(keys))),
                    uploads,
                    upload_pts,
                    len(res),
                    res.points,
                    fp.missed,
                    d.frame,
                    latency,
                    (c2 - c0 + time.thread_time() - c4) * 1e3,
                    self.renderer.name,
                    self.uploads.load_ms,
                    d.lod_answer_ms,
                    d.budget,
                    self.hmd.period * 1e3,
                ),
            )
            now = time.monotonic()
            self.viewer.save(now)
            if now - last_fps_t >= 1.0:
                self.fps = (self.frame - last_fps_frame) / (now - last_fps_t)
                last_fps_t, last_fps_frame = now, self.frame
            self.beat(lambda nodes=len(keys): self._report(nodes))

    def _report(self, nodes: int) -> tuple[str, dict]:
        """The heartbeat's state line and counters (``pcvr api status``)."""
        line = (
            f"rendering at {self.fps:.0f} fps: {nodes} nodes, {self._points_drawn} points, "
            f"{len(self.residency)} resident, {len(self.uploads.pending)} pending"
        )
        return line, {
            "frame": self.frame,
            "fps": self.fps,
            "gl_renderer": self.ctx.info.get("GL_RENDERER", ""),
            "transforms": self.clouds.transforms,
            "refused": self.uploads.refused,
            "overlay_points": self.overlay.points,
            "overlay_labels": self.overlay.labels,
            **self.clouds.note,
            **self._point_path_report(),
            **self.gc.counters(),
        }

    def _point_path_report(self) -> dict:
        """The point path the pipeline draws with and why (``point_path auto``: the figures it
        chose by), for render's heartbeat counters and so ``pcvr api status``."""
        choice = getattr(self.renderer, "path_choice", None)
        return choice.report() if choice is not None else {}

    def _log_point_path(self) -> None:
        """Log once per decision what ``point_path auto`` chose, with the figures."""
        choice = getattr(self.renderer, "path_choice", None)
        if choice is None or choice.chosen is None:
            return
        decision = (choice.chosen, choice.reason)
        if decision == getattr(self, "_logged_path", None):
            return
        self._logged_path = decision
        if self.config.get("point_path") == "auto":
            self.log.info("point path auto: %s (%s)", *decision)

    def close(self) -> None:
        try:
            self.hmd.close()
        finally:
            super().close()


if __name__ == "__main__":
    raise SystemExit(service_main(Render))
