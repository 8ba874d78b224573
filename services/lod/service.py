"""The lod service: the thin loop around the selection. Poses in, draw lists and load requests out.

Per new pose (only the newest one: a backlog of old poses is dropped, not answered): build the
selection request from the pose's eyes, the clouds' hierarchies and model matrices, the budget and
what render reports resident; run :func:`services.lod.select` (with ``partial_nodes``: the budget is filled to the point, the
first node that does not fit drawn in part); publish the draw list (front to
back, with point sizes and the points to draw of each node) tagged with the pose's frame and timestamp (render measures pose ->
draw-list latency from it); push a load request for the wanted non-resident nodes, in priority
order, whenever it changes (and every half second, so a restarted loader hears it).

Nodes the loader cannot read (``nodes_unreadable``, relayed by render) are *unavailable*: never
requested again, and passed through to their children by the selection (a resident node with no
points, :mod:`services.lod.kernel`), so a damaged file costs its own points, not the subtrees below
them. Their count is in the heartbeat (``unavailable_nodes``).

The dynamic budget: every ``frame_stats`` of render feeds its ``wall_ms`` (pose -> submit done, the
frame's work; the vsync wait is not in it) to the :class:`~services.lod.budget.BudgetController`,
whose budget the next selection uses, with ``saturated`` (anti-windup): the selection that frame
drew (``draw_list_frame``) left nodes out for the budget, and render drew (nearly) all of it, i.e.
loading had caught up; otherwise headroom does not raise the budget; and ``floor``, the points of
the roots in view in the newest selection (the scene's floor: the budget never goes below what
draws every cloud in view, and goes down to it on a slow machine). With
``dynamic_budget`` off the ``budget`` key is used as it is and the controller only keeps its frame
time statistics. The controller's state (budget, frame time, target, late frames, cuts, the floor,
and ``budget_limit``/``budget_limit_reason``: why the target is out of reach, if it is) is in this
service's heartbeat counters, i.e. in ``pcvr api status`` (``services.lod.counters`` and
``frame``) and the control panel; every ``draw_list`` carries the budget its selection used, per frame.

Per-frame costs kept off the loop: the resident set is a ``{cloud: node-id array}`` mapping built
once per *changed* ``resident`` message (render repeats unchanged ones every 30 frames: the same
object is kept, and the selection's conversion of it is memoised by identity); the drawn points
come from the selection (``points_drawn``); the stale-scheme re-request is one ``np.isin``.
"""

from __future__ import annotations

import os
import threading
import time
from collections import OrderedDict
from typing import Any

import numpy as np
import zmq

from protocol import exit_codes
from protocol import messages as M
from protocol.dataset import open_dataset
from services.lod.budget import BudgetController
from services.lod.selection import select
from services.lod.types import CloudView, Eye, SelectionRequest
from services.lod.warm import warm_up
from services.runtime.service import Service, service_main
from services.runtime.transport import receive

REREQUEST_S = 0.5
# a compile still running after this is stuck: fail, and be restarted (PCVR_LOD_WARM_UP_LIMIT_S overrides)
WARM_UP_LIMIT_S = float(os.environ.get("PCVR_LOD_WARM_UP_LIMIT_S", "300"))
RECENT_SELECTIONS = 256  # pose frame -> (points selected, nodes over budget), for the frame stats


class WarmUpStuck(RuntimeError):
    """The kernels' compile hung: the service exits with an error line and the launcher restarts it
    (a stuck compile would otherwise beat forever and never answer a pose)."""

    exit_code = exit_codes.FAILED


def depth_range_of(proj: np.ndarray) -> str:
    """The clip-depth convention of a perspective projection (column vectors, ``w = -z_eye``).

    The ``pose`` message carries OpenGL projections (depth -1..1, SPEC.md); a reverse-Z one (depth
    falls with distance: ``P[2, 3] > 0``, e.g. the pipeline's infinite ``perspective``) is
    glClipControl's 0..1. A forward 0..1 projection cannot be told from a -1..1 one by its matrix;
    read as -1..1 its near plane moves slightly towards the eye, which keeps more, never less.
    """
    return "zero_to_one" if float(proj[2, 3]) > 0.0 else "neg_one_to_one"


def pose_eyes(pose: M.Pose) -> tuple[Eye, ...]:
    """The selection's eyes of a ``pose`` message (float64 matrices, the per-eye viewport)."""
    eyes = []
    for v, p in zip(pose.views, pose.projs):
        proj = np.asarray(p, np.float64).reshape(4, 4)
        eyes.append(
            Eye(
                view=np.asarray(v, np.float64).reshape(4, 4),
                proj=proj,
                viewport=(pose.width, pose.height),
                depth_range=depth_range_of(proj),
            )
        )
    return tuple(eyes)


def resident_mapping(keys: np.ndarray) -> dict[int, np.ndarray]:
    """Node keys (``cloud << 32 | node``) -> ``{cloud: sorted node ids}``, the selection's fast form."""
    c, n = M.split_keys(np.asarray(keys, np.uint64))
    if not len(c):
        return {}
    order = np.lexsort((n, c))
    c, n = c[order], n[order].astype(np.int64)
    cuts = np.flatnonzero(np.diff(c)) + 1
    return {int(cc[0]): nn for cc, nn in zip(np.split(c, cuts), np.split(n, cuts))}


class Lod(Service):
    name = "lod"

    def __init__(self, run_dir: str):
        super().__init__(run_dir)
        self.datasets = [open_dataset(p) for p in self.info.datasets]
        self.models = [np.asarray(m, np.float64).reshape(4, 4) for m in self.info.scene.get("models", [])]
        self.models += [np.eye(4)] * (len(self.datasets) - len(self.models))
        self.sub = self.socket(
            zmq.SUB,
            connect="render_pub",
            subscribe=(M.Pose.TYPE, M.Resident.TYPE, M.FrameStats.TYPE, M.NodesUnreadable.TYPE),
            hwm=50,
        )
        self.budget = BudgetController.from_config(self.config)
        self.interaction_sub = self.socket(zmq.SUB, connect="interaction_pub", subscribe=(M.CloudModel.TYPE,))
        self.pub = self.socket(zmq.PUB, bind="lod_pub", hwm=10)
        self.to_loader = self.socket(zmq.PUSH, connect="loader_in", hwm=50)
        self.resident: dict[int, np.ndarray] = {}  # drawable: resident in any scheme
        self.stale_keys = np.zeros(0, np.uint64)  # resident only in another scheme (sorted)
        self._resident_msg: tuple = (None, None)  # (keys, stale) bytes of the last resident message
        self.unavailable: dict[int, np.ndarray] = {}  # points that do not read: a new object per change
        self.unavailable_keys = np.zeros(0, np.uint64)  # the same nodes as sorted node keys
        self.previous = None
        self.floor = 0  # points of the roots in view in the newest selection
        self.recent: OrderedDict[int, tuple[int, int]] = OrderedDict()
        self.last_request: tuple = ()
        self.last_request_t = 0.0
        self.seq = 0
        self.stats: dict[str, Any] = {
            "selections": 0,
            "select_ms": 0.0,
            "drawn": 0,
            "wanted": 0,
            "points_drawn": 0,
            "points_selected": 0,
            "unavailable_nodes": 0,
        }
        self.log.info(
            "selection: services.lod.select; dynamic budget %s, target %.1f fps, budget %d",
            "on" if self.budget.enabled else "off",
            self.budget.target_fps,
            self.budget.budget,
        )
        # the kernels compile (or load from numba's cache) beside the loop, which keeps beating
        self.warm = threading.Event()
        self.warm_started = time.monotonic()
        threading.Thread(target=self._warm_up, name="lod-warm-up", daemon=True).start()

    @property
    def starting(self) -> bool:
        return not self.warm.is_set()

    def _warm_up(self) -> None:
        try:
            secs = warm_up([d.nodes for d in self.datasets])
            self.log.info(
                "selection kernels ready (%.1f s%s)",
                secs,
                ": compiled, now in numba's cache"
                if secs > 3
                else ", from numba's cache"
                if secs > 0.1
                else ", already in memory",
            )
        except Exception as exc:  # the first pose compiles them then, in the loop
            self.log.warning(
                "selection warm-up failed (%s: %s); the first pose compiles them in the loop "
                "(a long compile there is killed as a hang)",
                type(exc).__name__,
                exc,
            )
        finally:
            self.warm.set()

    # ---- budget ---------------------------------------------------------------------------------
    def on_config(self, changed) -> None:
        b = self.budget
        if "budget" in changed:
            fresh = BudgetController.from_config(self.config)  # its limits follow the budget
            b.min_budget, b.max_budget = fresh.min_budget, fresh.max_budget
            b.set_budget(int(self.config["budget"]))
        if "target_fps" in changed:
            b.set_target_fps(float(self.config["target_fps"]))
        if "dynamic_budget" in changed:
            b.enabled = bool(self.config["dynamic_budget"])
            b.set_budget(int(self.config["budget"]))  # on: start from the configured budget
            self.log.info(
                "dynamic budget %s (budget %d, target %.1f fps)", "on" if b.enabled else "off", b.budget, b.target_fps
            )

    def budget_points(self) -> int:
        return self.budget.budget if self.budget.enabled else int(self.config["budget"])

    def on_frame_stats(self, msg: M.FrameStats) -> None:
        """One frame's measured time into the controller (it only keeps statistics when off).

        Until this process has sent its first draw list, render draws the list of the lod before
        it, and its stats carry that list's budget: a restarted lod resumes from it. Starting from
        the configured budget instead (3M points by default, where llvmpipe holds ~5k) made render
        draw hundreds of times the points for the seconds the controller took to come down: the
        longest render stall a lod restart caused. Those frames are not fed to the controller: they
        were drawn from lists it did not choose, and before its first selection it knows no floor."""
        self.budget.vsync_ms = float(msg.vsync_ms)
        if not self.stats["selections"] and self.budget.enabled and int(msg.budget) > 0:
            if self.budget.budget != int(msg.budget):
                self.log.info("budget resumed at %d points, the budget of the draw list render draws", msg.budget)
            self.budget.set_budget(int(msg.budget))
            return
        drawn = self.recent.get(int(msg.draw_list_frame))
        saturated = drawn is not None and drawn[1] > 0 and int(msg.points) >= self.budget.used_fraction * drawn[0]
        # it ignores a NaN wall_ms
        self.budget.update(msg.wall_ms, int(msg.points), saturated=saturated, floor=self.floor)

    def counters(self) -> dict[str, Any]:
        """Heartbeat counters: the selection's and the controller's state (``pcvr api status``)."""
        st = self.budget.state()
        return {
            **self.stats,
            "budget": self.budget_points(),
            "dynamic_budget": st["enabled"],
            "target_fps": st["target_fps"],
            "target_ms": st["target_ms"],
            "setpoint_ms": st["setpoint_ms"],
            "budget_trim": st["trim"],
            "budget_late_share": st["share"],
            "frame_ms": st["frame_ms"],
            "frame_ms_avg": st["frame_ms_avg"],
            "budget_frames": st["frames"],
            "late_frames": st["late_frames"],
            "budget_cuts": st["cuts"],
            "budget_floor": st["floor"],
            "budget_limit": st["limit"],
            "budget_limit_reason": st["limit_reason"],
            "target_reachable": st["limit"] != "floor",
        }

    def on_cloud_model(self, msg: M.CloudModel) -> None:
        if 0 <= msg.cloud < len(self.models):
            self.models[msg.cloud] = np.array(msg.matrix)
            # in the heartbeat: which model matrix culls the cloud now (tests, status)
            self.stats["transforms"] = self.stats.get("transforms", 0) + 1
            self.stats[f"model_{msg.cloud}"] = self.models[msg.cloud].ravel().tolist()

    # ---- resident ---------------------------------------------------------------------------------
    def on_resident(self, msg: M.Resident) -> None:
        """A new mapping only when render's set changed: an unchanged one keeps its memoised conversion."""
        seen = (msg.keys.tobytes(), msg.stale.tobytes())
        if seen == self._resident_msg:
            return
        self._resident_msg = seen
        keys, stale = msg.keys, msg.stale
        # drawable = resident in any scheme: a scheme switch recolours, it never empties the view
        self.resident = resident_mapping(np.concatenate([keys, stale]))
        self.stale_keys = np.sort(stale)

    def on_nodes_unreadable(self, msg: M.NodesUnreadable) -> None:
        """Add the loader's unreadable nodes to the unavailable set (a new mapping: the selection
        memoises its conversion by identity)."""
        keys = M.node_keys(msg.clouds, msg.nodes) if len(msg.clouds) == len(msg.nodes) else None
        if keys is None:
            self.log.warning("skipped a nodes_unreadable with %d clouds for %d nodes", len(msg.clouds), len(msg.nodes))
            return
        new = np.setdiff1d(keys, self.unavailable_keys)
        if not len(new):
            return
        self.unavailable_keys = np.union1d(self.unavailable_keys, new)
        self.unavailable = resident_mapping(self.unavailable_keys)
        self.stats["unavailable_nodes"] = len(self.unavailable_keys)
        self.log.info(
            "%d node(s) do not read (%d in all): not requested again, their children are selected instead",
            len(new),
            len(self.unavailable_keys),
        )

    # ---- one selection ------------------------------------------------------------------------------
    def select(self, pose: M.Pose):
        clouds = [CloudView(i, d.nodes, self.models[i]) for i, d in enumerate(self.datasets)]
        req = SelectionRequest.from_config(
            self.config,
            clouds,
            pose_eyes(pose),
            resident=self.resident,
            previous=self.previous,
            budget_points=self.budget_points(),
            partial_nodes=True,
            unavailable=self.unavailable,
        )
        sel = select(req)
        self.previous = sel
        self.floor = sel.stats.points_floor
        return sel

    def answer(self, env, pose: M.Pose) -> None:
        t0 = time.perf_counter()
        sel = self.select(pose)
        ms = (time.perf_counter() - t0) * 1e3
        dc = np.asarray(sel.draw_cloud, np.int32)
        dn = np.asarray(sel.draw_node, np.int32)
        sizes = np.asarray(sel.draw_point_size_px, np.float32)
        counts = np.asarray(sel.draw_count, np.int32)
        pts = int(sel.points_drawn)
        self.recent[int(pose.frame)] = (int(sel.points_selected), int(sel.stats.over_budget))
        while len(self.recent) > RECENT_SELECTIONS:
            self.recent.popitem(last=False)
        self.send(
            self.pub,
            M.DrawList(
                pose.frame, env.ts, dc, dn, sizes, self.config["color_scheme"], self.budget_points(), pts, counts
            ),
        )
        lc, ln = np.asarray(sel.load_cloud, np.int32), np.asarray(sel.load_node, np.int32)
        if len(self.stale_keys) and len(dn):  # drawn in an old colour scheme: load again, after the holes
            again = np.isin(M.node_keys(dc, dn), self.stale_keys, assume_unique=True)
            if len(self.unavailable_keys) and again.any():  # an old copy drawn, never a new one
                again &= ~np.isin(M.node_keys(dc, dn), self.unavailable_keys, assume_unique=True)
            if again.any():
                lc, ln = np.r_[lc, dc[again]], np.r_[ln, dn[again]]
        key = (self.config["color_scheme"], lc.tobytes(), ln.tobytes())
        now = time.monotonic()
        # an empty request too, once: it cancels what the loader still has queued
        if key != self.last_request or (len(lc) and now - self.last_request_t > REREQUEST_S):
            self.seq += 1
            self.send(self.to_loader, M.LoadRequest(self.seq, lc, ln, self.config["color_scheme"]))
            self.last_request, self.last_request_t = key, now
        self.stats.update(
            selections=self.stats["selections"] + 1,
            select_ms=ms,
            drawn=len(dn),
            wanted=len(ln),
            points_drawn=pts,
            points_selected=int(sel.points_selected),
        )

    def run(self) -> None:
        poller = zmq.Poller()
        poller.register(self.sub, zmq.POLLIN)
        poller.register(self.control, zmq.POLLIN)
        last_state = ""
        last_pose = -1e9
        held = None  # the newest pose while the kernels compile
        while not self.stopping:
            self.poll_control()
            for _, msg in receive(self.interaction_sub, self.log):
                if isinstance(msg, M.CloudModel):
                    self.on_cloud_model(msg)
            newest = None
            for env, msg in receive(self.sub, self.log):
                if isinstance(msg, M.Pose):
                    newest = (env, msg)
                elif isinstance(msg, M.FrameStats):
                    self.on_frame_stats(msg)
                elif isinstance(msg, M.Resident):
                    self.on_resident(msg)
                elif isinstance(msg, M.NodesUnreadable):
                    self.on_nodes_unreadable(msg)
            now = time.monotonic()
            if not self.warm.is_set():  # answered once the kernels are ready
                held, newest = newest or held, None
                if now - self.warm_started > WARM_UP_LIMIT_S:
                    raise WarmUpStuck(f"the selection kernels did not compile within {WARM_UP_LIMIT_S:.0f} s")
            elif held is not None:
                newest, held = newest or held, None
            if newest is not None:
                self.answer(*newest)
                last_pose = now
            s = self.stats
            if not self.warm.is_set():
                line = "compiling: the selection kernels (once after an install, ~20 s)"
            elif now - last_pose < 1.0:
                line = (
                    f"selecting: {s['drawn']} nodes drawn, {s['wanted']} wanted, budget {self.budget_points()}"
                    f"{' (dynamic)' if self.budget.enabled else ''}, {s['select_ms']:.1f} ms"
                )
            else:
                line = "waiting for poses"
            if line.split(":")[0] != last_state:
                last_state = line.split(":")[0]
                self.log.info("%s", line)
            self.beat(lambda line=line: (line, self.counters()))
            if newest is None:
                poller.poll(20)


if __name__ == "__main__":
    raise SystemExit(service_main(Lod))
