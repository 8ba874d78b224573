"""The render service: the 90 Hz frame loop and nothing else.

One frame: wait for the HMD's poses (the only wait), publish the pose, drain every socket without
blocking (draw lists, node-ready announcements, config, commands, actions), copy ready slots from
shared memory to the GPU within the per-frame upload budget (and release the slots to the
loader), draw the resident part of the newest draw list (a node whose data is missing is simply
not drawn; its ancestors are, because lod selects whole subtrees top-down), submit, publish frame
stats. Nothing in the loop waits on a disk, a socket or another process: if lod or the loader
dies, render keeps drawing what is resident until they are back.

The points themselves are drawn by :mod:`services.render.pipeline` when it exports
``PointPipeline``, else by the fallback :mod:`services.render.simple_points`.

This module holds the process: its sockets and state, the socket draining, view saving and the
loop. The rest are mix-ins of :class:`Render`: interaction's actions and overlay
(:mod:`services.render.actions`), the uploads of announced nodes (:mod:`services.render.uploads`)
and the API commands (:mod:`services.render.commands`).
"""
from __future__ import annotations

import os
import time
from collections import deque

import numpy as np
import zmq

from protocol import messages as M
from protocol.shm import Pool, PoolSpec
from protocol.transport import drain
from services.inbox import decoded
from services.launcher.service_base import Service, service_main
from services.render.actions import InteractionActions
from services.render.commands import RenderCommands
from services.render.hmd import open_hmd
from services.render.point_renderer import EyeView, NodeDraws, PointRenderer
from services.render.service_state import Residency, eye_views, restore_view, rig_event_value, rig_ray, view_state, write_view
from services.render.uploads import NodeUploads


def make_renderer(ctx, size, config, capacity: int, which: str = "auto", scene: dict | None = None) -> PointRenderer:
    """The renderer the run option ``pipeline`` names, configured: ``auto`` the multi-pass
    pipeline, ``simple`` the bare GL_POINTS pass (which takes its elevation ramp from the
    ``scene`` box). Each is imported only when chosen; an import error is an error."""
    if which == "auto":
        from services.render.pipeline import PointPipeline
        renderer = PointPipeline(ctx, size, config, capacity)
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


class Render(InteractionActions, NodeUploads, RenderCommands, Service):
    name = "render"

    def __init__(self, run_dir: str):
        super().__init__(run_dir)
        opts = self.info.options
        self.hmd = open_hmd(self.info.hmd, scale=float(opts.get("scale", 0.15)), scene=self.info.scene,
                            path=opts.get("path"), speed=float(opts.get("speed", 1.0)))
        import moderngl
        if hasattr(self.hmd, "make_context"):          # desktop: the window's context
            self.ctx = self.hmd.make_context()
        else:                                          # headless EGL (simulated; openvr submits textures)
            self.ctx = moderngl.create_standalone_context(backend="egl", require=450)
        self.pipe = make_renderer(self.ctx, self.hmd.size, self.config, int(self.config["gpu_memory_points"]),
                                  str(opts.get("pipeline", "auto")), self.info.scene)
        self.pipe_name = self.pipe.name
        self.capacity = int(self.config["gpu_memory_points"])
        self.pool = Pool.attach(PoolSpec.from_dict(self.info.pool))
        self.models = [np.asarray(m, np.float64).reshape(4, 4) for m in self.info.scene.get("models", [])]
        self.pub = self.socket(zmq.PUB, bind="render_pub", hwm=20)
        self.inbox = self.socket(zmq.PULL, bind="render_in", hwm=10000)
        self.lists = self.socket(zmq.SUB, connect="lod_pub", subscribe=(M.DrawList.TYPE,), hwm=10)
        self.actions = self.socket(zmq.SUB, connect="interaction_pub", subscribe=(M.Action.TYPE, M.Overlay.TYPE))
        self.to_loader = self.socket(zmq.PUSH, connect="loader_in", hwm=1000)
        self.instance = f"{os.getpid()}"
        self.send(self.to_loader, M.RenderHello(self.instance))
        self.res = Residency()
        self.stale = 0
        self.refused = 0                        # uploads the pipeline refused (no free range large enough)
        self.pending: deque = deque()
        self.loader_epoch = None
        self.draw_keys = np.zeros(0, np.int64)
        self.draw_sizes = np.zeros(0, np.float32)
        self.draw_frame = -1
        self.draw_budget = -1
        self.rig = np.eye(4)
        self.head = np.eye(4)                   # rig @ the HMD's head, in the scene (the turn pivot)
        self.path_note = ({"spec": str(opts["path"]), "speed": float(opts.get("speed", 1.0)), "loop": True,
                           "t0_wall": time.time()} if opts.get("path") and hasattr(self.hmd, "set_pose") else None)
        # a restarted render: the viewer where the dead one left them (rig, simulated pose or path)
        self.rig, path = restore_view(run_dir, self.hmd, self.log)
        self.path_note = path or self.path_note
        self.view_saved: dict | None = None
        self.view_saved_t = 0.0
        self.transforms = 0
        self.model_note: dict = {}              # heartbeat: the model matrix of each transformed cloud
        self.overlay_msg = None                 # newest overlay from interaction (markers, lines)
        self.overlay_shown = None               # (clouds, points, segments, labels) drawn now
        self.overlay_points = 0
        self.overlay_labels = 0
        self.pointers_shown = False             # controller rays handed to the pipeline last frame
        self.frame = 0
        self.fps = 0.0
        self.log.info("%s HMD, %dx%d per eye (scale %.2f), %s, pool %s", self.info.hmd, *self.hmd.size,
                      float(opts.get("scale", 0.15)), self.pipe_name, self.pool.spec.name)

    def on_config(self, changed):
        notes = self.pipe.configure(self.config)
        self.log.info("config changed: %s%s", ", ".join(changed), f" ({'; '.join(notes)})" if notes else "")

    # ---- one frame's phases -------------------------------------------------------------------
    def drain_sockets(self) -> float:
        """Returns the pose -> draw-list latency in ms when a new draw list arrived, else -1."""
        latency = -1.0
        for env, cmd in self.poll_control():
            self.command(env, cmd)
        overlay_dirty = False
        for env, msg in decoded(drain(self.actions), self.log):
            if isinstance(msg, M.Overlay):
                self.overlay_msg = msg
                overlay_dirty = True
            elif isinstance(msg, M.Action):
                try:
                    dirty = self.action(msg)
                except (ValueError, TypeError, KeyError, IndexError, AttributeError) as exc:
                    self.log.warning("skipped a malformed %r action from %s: %s", msg.name, env.sender or "?", exc)
                    continue
                overlay_dirty = overlay_dirty or dirty
        if overlay_dirty:
            self.update_overlay()
        newest = None
        self.lod_answer_ms = -1.0
        for env, msg in decoded(drain(self.lists), self.log):
            if not isinstance(msg, M.DrawList):
                continue
            try:
                c, n = M.arr(msg.clouds, np.int32), M.arr(msg.nodes, np.int32)
                sizes = M.arr(msg.sizes, np.float32)
                if not len(c) == len(n) == len(sizes):
                    raise ValueError(f"{len(c)} clouds, {len(n)} nodes, {len(sizes)} sizes")
                keys = M.node_keys(c, n).astype(np.int64)
            except (ValueError, TypeError) as exc:
                self.log.warning("skipped a malformed 'draw_list' message from %s: %s", env.sender or "?", exc)
                continue
            newest = msg
            self.lod_answer_ms = (env.ts - msg.pose_ts) * 1e3
            self.draw_keys, self.draw_sizes = keys, sizes
        if newest is not None:
            self.draw_frame = newest.frame
            self.draw_budget = int(newest.budget)
            latency = (time.monotonic() - newest.pose_ts) * 1e3
        for env, msg in decoded(drain(self.inbox), self.log):
            if isinstance(msg, M.NodeReady):
                if self.loader_epoch is None:
                    self.loader_epoch = msg.epoch
                if msg.epoch == self.loader_epoch:
                    self.pending.append(msg)
            elif isinstance(msg, M.LoaderHello) and msg.epoch != self.loader_epoch:
                self.log.info("loader epoch %s: dropping %d stale announcements", msg.epoch, len(self.pending))
                self.loader_epoch = msg.epoch
                self.pending.clear()
        return latency

    def save_view(self, now: float, force: bool = False) -> None:
        """Write the viewer's place to the run dir when it changed, at most 4 times a second."""
        if not force and now - self.view_saved_t < 0.25:
            return
        self.view_saved_t = now
        state = view_state(self.rig, self.hmd, self.path_note if hasattr(self.hmd, "set_pose") else None)
        if state != self.view_saved:
            try:
                write_view(self.run_dir, state)
                self.view_saved = state
            except OSError as exc:
                self.log.warning("could not save the view: %s", exc)

    # ---- the loop -----------------------------------------------------------------------------
    def run(self) -> None:
        last_fps_t, last_fps_frame = time.monotonic(), 0
        last_resident_frame = -100
        while not self.stopping:
            fp = self.hmd.wait_poses()
            c0, t0 = time.thread_time(), time.perf_counter()
            self.frame += 1
            head = self.head = self.rig @ fp.head
            pointers = getattr(fp, "pointers", ())
            if (pointers or self.pointers_shown) and hasattr(self.pipe, "set_pointers"):
                self.pipe.set_pointers([rig_ray(self.rig, r) for r in pointers])   # controllers, through the rig
                self.pointers_shown = bool(pointers)
            views, projs, tans = eye_views(self.hmd, head)
            w, h = self.hmd.size
            self.send(self.pub, M.Pose(self.frame, fp.t_display, head.ravel().tolist(),
                                       [v.ravel().tolist() for v in views], [p.ravel().tolist() for p in projs],
                                       [list(t) for t in tans], w, h))
            for src, kind, code, value in self.hmd.poll_input():
                self.send(self.pub, M.InputEvent(src, kind, code, rig_event_value(self.rig, kind, value)))
            latency = self.drain_sockets()
            t1 = time.perf_counter()
            uploads, upload_pts = self.upload()
            t2 = time.perf_counter()
            c2 = time.thread_time()
            keys, sizes = self.res.drawable(self.draw_keys, self.draw_sizes, self.frame)
            eyes = [EyeView(views[e], self.pipe.eye_projection(tans[e], projs[e]), self.hmd.hidden_mesh(e))
                    for e in (0, 1)]
            draws = NodeDraws(np.asarray(keys, np.int64), np.asarray(sizes, np.float32))
            timings = self.pipe.render(eyes, draws)
            t3 = time.perf_counter()
            self.hmd.submit(self.pipe, self.ctx)
            t4 = time.perf_counter()
            c4 = time.thread_time()
            scheme = self.config["color_scheme"]
            if self.res.changed and self.frame - last_resident_frame >= 3 or self.frame - last_resident_frame >= 30:
                self.send(self.pub, M.Resident(self.frame, self.res.keys_in(scheme).tobytes(), scheme,
                                               self.res.keys_not_in(scheme).tobytes()))
                self.res.changed = False
                last_resident_frame = self.frame
            cpu_ms = (time.thread_time() - c0) * 1e3
            gpu = timings.get("gpu_ms")
            self.send(self.pub, M.FrameStats(
                self.frame, cpu_ms, float(gpu) if gpu is not None else (t4 - t3) * 1e3, (t4 - t0) * 1e3, (t1 - t0) * 1e3, (t2 - t1) * 1e3,
                (t3 - t2) * 1e3, (t4 - t3) * 1e3, int(timings.get("points", 0)), int(timings.get("nodes", len(keys))),
                uploads, upload_pts, len(self.res), self.res.points, fp.missed, self.draw_frame, latency,
                (c2 - c0 + time.thread_time() - c4) * 1e3, self.pipe_name, self.load_ms, self.lod_answer_ms,
                self.draw_budget))
            now = time.monotonic()
            self.save_view(now)
            if now - last_fps_t >= 1.0:
                self.fps = (self.frame - last_fps_frame) / (now - last_fps_t)
                last_fps_t, last_fps_frame = now, self.frame
            self.beat(f"rendering at {self.fps:.0f} fps: {len(keys)} nodes, {timings.get('points', 0)} points, "
                      f"{len(self.res)} resident, {len(self.pending)} pending", {"frame": self.frame, "fps": self.fps, "transforms": self.transforms, "refused": self.refused,
                                "overlay_points": self.overlay_points, "overlay_labels": self.overlay_labels, **self.model_note})

    def close(self) -> None:
        try:
            self.hmd.close()
        finally:
            super().close()


if __name__ == "__main__":
    raise SystemExit(service_main(Render))
