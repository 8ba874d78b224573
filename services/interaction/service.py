"""The interaction service (paper section 3.4): input events in, rig moves, config changes and
cloud models out; picking, measuring, cloud transforms.

Inputs are HMD controller and desktop keyboard/mouse events (published by render on
``render_pub``) and events sent through the socket API (``send_input``, relayed by the launcher on
``control``). :func:`~services.interaction.bindings.map_event` turns one event into what it asks
for. Published on ``interaction_pub``: ``rig_move`` (render moves the rig), ``config_change``
(the launcher validates and publishes it to everyone), ``shutdown_asked``, ``cloud_model`` (render
and lod take the new float64 model matrix: drawing and culling follow) and ``overlay`` (the picked
points and measurements render draws, on every change and every second). Intents handled here:
``pick`` (trigger: snap the controller's or the eye centre's ray to a data point; the second
trigger measures from the first), ``grip`` (held: moves scale and rotate the selected cloud),
``transform``, ``teleport``, ``measure_clear``, ``menu``, and the desktop view's navigation
(orbit, pan, zoom to the cursor, fly, fit, top view: :mod:`~services.interaction.navigation`;
a double click picks along the cursor's ray and the point becomes the orbit's pivot).

The API requests that need the data (``measure_*``, ``transform``, ``navigate``) are forwarded by
the launcher on ``control`` and answered with their typed replies: the data and the state are
here, and picking reads the memory-mapped datasets in this process, so render's 90 Hz loop never
waits for it. A bad argument is the caller's error: one sentence in the error reply.

What is picked, measured and placed is :class:`~services.interaction.scene.Scene`'s, which keeps
it in the run dir; this process holds the sockets, what render last reported (pose, resident
nodes), the grip, and the counters of its heartbeat. Matrices and the overlay are published again
every second so a restarted render or lod catches up; render hands an overlay to its pipeline only
when its content differs, so a repeat costs little, and the seq grows with every change.
Every socket is read through :func:`services.runtime.transport.receive`: a malformed message is skipped.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import zmq

from protocol import api as A
from protocol import codec
from protocol import messages as M
from services.interaction import viewer
from services.interaction.arguments import fmt_point
from services.interaction.bindings import NAVIGATION, Intent, map_event
from services.interaction.navigation import Navigator, cursor_ray
from services.interaction.scene import Scene
from services.runtime.service import Service, service_main
from services.runtime.transport import receive


class Interaction(Service):
    name = "interaction"

    def __init__(self, run_dir: str):
        super().__init__(run_dir)
        self.events = self.socket(
            zmq.SUB, connect="render_pub", subscribe=(M.InputEvent.TYPE, M.Pose.TYPE, M.Resident.TYPE), hwm=200
        )
        self.control.setsockopt(zmq.SUBSCRIBE, M.InputEvent.TYPE.encode())
        self.pub = self.socket(zmq.PUB, bind="interaction_pub")
        arrangement = self.info.scene
        lo, hi = arrangement.get("bbox_min", [0, 0, 0]), arrangement.get("bbox_max", [50, 50, 0])
        self.step = max(0.5, 0.02 * max(b - a for a, b in zip(lo, hi, strict=False)))
        self.scene = Scene(self.info.datasets, arrangement.get("models", []), Path(run_dir) / "interaction.json")
        self.nav = Navigator(lo, hi, lambda o, d: self.scene.ray_hit(o, d, self._focal_px))
        self.pose: M.Pose | None = None
        self.grip = False
        self.counts = {
            "events": 0,
            "actions": 0,
            "picks": 0,
            "measurements": len(self.scene.measurements),
            "transforms": 0,
            "pick_ms": 0.0,
        }
        self.answer_requests(
            {
                A.MeasurePick: self.measure_pick,
                A.MeasureRay: self.measure_ray,
                A.MeasureDistance: self.measure_distance,
                A.MeasureList: self.measure_list,
                A.MeasureClear: self.measure_clear,
                A.TransformRequest: self.transform,
                A.NavigateRequest: self.navigate,
            }
        )
        self._last_republish = 0.0
        self._overlay_key = None
        self._overlay_seq = 0

    # ---- the API requests: the request in, the scene's answer out -----------------------------------
    def measure_pick(self, r: A.MeasurePick) -> A.MeasurePickReply:
        return codec.from_body(
            A.MeasurePickReply, self._picked(self.scene.pick_point(r.xyz, r.cloud, r.frame, r.radius, r.scope))
        )

    def measure_ray(self, r: A.MeasureRay) -> A.MeasureRayReply:
        return codec.from_body(
            A.MeasureRayReply,
            self._picked(
                self.scene.pick_ray(
                    r.origin,
                    r.direction,
                    r.frame,
                    r.radius,
                    r.radius_px,
                    r.scope,
                    r.cloud,
                    how="api ray",
                    focal_px=self._focal_px,
                )
            ),
        )

    def measure_distance(self, r: A.MeasureDistance) -> A.MeasureDistanceReply:
        return codec.from_body(A.MeasureDistanceReply, self.scene.measure(r.a, r.b))

    def measure_list(self, r: A.MeasureList) -> A.MeasureListReply:
        return A.MeasureListReply(list(self.scene.points.values()), list(self.scene.measurements), self.scene.pending)

    def measure_clear(self, r: A.MeasureClear) -> A.MeasureClearReply:
        return A.MeasureClearReply(self.scene.clear())

    def transform(self, r: A.TransformRequest) -> A.TransformReply:
        return codec.from_body(
            A.TransformReply,
            self._transformed(self.scene.transform(r.cloud, r.scale, r.rotate_z, r.pivot, r.reset, r.matrix)),
        )

    def navigate(self, r: A.NavigateRequest) -> A.NavigateReply:
        move = self._navigate(r.translate, r.yaw, r.teleport, r.reset)
        return A.NavigateReply(move.translate, move.yaw, move.reset)

    # ---- what a pick, a transform and a move send and count ---------------------------------------
    def _focal_px(self) -> float:
        return viewer.focal_px(self.pose)

    def _picked(self, rec: dict) -> dict:
        self.counts["picks"] += 1
        self.counts["pick_ms"] = rec["pick_ms"]
        self.log.info(
            "picked %s: cloud %d node %d %s %s (%s, %.2f ms)",
            rec["id"],
            rec["cloud"],
            rec["node"],
            fmt_point(rec["world"]),
            rec["unit"],
            rec["how"],
            rec["pick_ms"],
        )
        return rec

    def _transformed(self, out: dict) -> dict:
        self.publish(M.CloudModel(out["cloud"], out["matrix"]))
        self.counts["transforms"] += 1
        self.log.info("cloud %d: scale %.4g, centre %s", out["cloud"], out["scale"], fmt_point(out["centre"]))
        return out

    def _navigate(self, translate=None, yaw=None, teleport=None, reset: bool = False) -> M.RigMove:
        move = viewer.rig_move(self.pose, translate, yaw, teleport, reset)
        self.publish(move)
        return move

    # ---- events -----------------------------------------------------------------------------------
    def handle(self, ev) -> None:
        if not isinstance(ev, M.InputEvent):
            return
        self.counts["events"] += 1
        try:
            actions = map_event(ev, self.config, self.step, self.grip)
        except (ValueError, TypeError, AttributeError) as exc:  # e.g. a value that is no number
            self.log.warning("skipped a malformed input event from %s: %s", ev.source, exc)
            return
        for action in actions:
            if isinstance(action, Intent):
                try:
                    self.local(action)
                except (ValueError, TypeError, KeyError, IndexError) as exc:
                    self.log.info("%s %s %s: %s", ev.source, ev.kind, ev.code, exc)
                continue
            self.publish(action)
            self.log.info("%s %s %s -> %s %s", ev.source, ev.kind, ev.code, action.TYPE, codec.body_of(action))

    def publish(self, msg) -> None:
        self.send(self.pub, msg)
        self.counts["actions"] += 1

    def local(self, action: Intent) -> None:
        a = action.args
        if action.name == "grip":
            self.grip = bool(a.get("held"))
        elif action.name == "pick":
            if "ray" in a:
                origin, direction = a["ray"][:3], a["ray"][3:6]
            elif "cursor" in a:  # the desktop view's double click
                origin, direction = cursor_ray(self.pose, *a["cursor"])
            else:
                origin, direction = viewer.eye_ray(self.pose)
            rec = self._picked(
                self.scene.pick_ray(origin, direction, how=f"trigger ({a.get('source', '')})", focal_px=self._focal_px)
            )
            self.nav.picked = np.asarray(rec["scene"], np.float64)  # the desktop view orbits about it
            m = self.scene.measure_from_pending(rec["id"])
            if m is not None:
                self.log.info(
                    "measured %s: slope %.4f %s (horizontal %.4f, vertical %.4f)",
                    m["id"],
                    m["slope"],
                    m["unit"],
                    m["horizontal"],
                    m["vertical"],
                )
        elif action.name == "measure_clear":
            self.scene.clear()
        elif action.name == "transform":
            self._transformed(
                self.scene.transform(
                    self.scene.selected, scale=a.get("scale"), rotate_z=a.get("rotate_z"), stream=bool(a.get("stream"))
                )
            )
        elif action.name == "teleport":
            target = self.scene.teleport_target()
            self._navigate(teleport=(target + np.array([0.0, 0.0, viewer.EYE_HEIGHT])).tolist())
        elif action.name in NAVIGATION:
            move = self.nav.act(action.name, self.pose, a)
            if move is not None:
                self.publish(move)
        elif action.name == "menu":
            self.log.info("menu button (%s): nothing is bound to it", action.args.get("source", ""))

    # ---- what is published every turn and every second ---------------------------------------------
    def publish_overlay(self, force: bool = False) -> None:
        """The overlay when the points or measurements changed, or with ``force``."""
        key = self.scene.overlay_key()
        if key != self._overlay_key:
            self._overlay_key = key
            self._overlay_seq += 1
        elif not force:
            return
        o = self.scene.overlay()
        self.send(self.pub, M.Overlay(self._overlay_seq, o.clouds, o.world, o.segments, o.labels))

    def republish(self) -> None:
        for c, matrix in self.scene.moved():
            self.send(self.pub, M.CloudModel(c, matrix))

    # ---- the loop ---------------------------------------------------------------------------------
    def run(self) -> None:
        poller = zmq.Poller()
        poller.register(self.events, zmq.POLLIN)
        poller.register(self.control, zmq.POLLIN)
        self.republish()
        while not self.stopping:
            # control carries config/stop/commands and relayed API input events
            for _, msg in self.poll_control():
                self.handle(msg)
            for _, msg in receive(self.events, self.log):
                if isinstance(msg, M.Pose):
                    self.pose = msg
                elif isinstance(msg, M.Resident):
                    keys = np.r_[msg.keys, msg.stale]
                    c, n = M.split_keys(keys)
                    self.scene.resident = {int(ci): n[c == ci] for ci in np.unique(c)}
                else:
                    self.handle(msg)
            now = time.monotonic()
            self.scene.save_models()
            republish = now - self._last_republish >= 1.0
            self.publish_overlay(force=republish)
            if republish:
                self._last_republish = now
                self.republish()
            self.counts["measurements"] = len(self.scene.measurements)
            self.beat(
                lambda: (
                    f"listening: {self.counts['events']} events, {self.counts['actions']} actions, "
                    f"{self.counts['picks']} picks",
                    dict(self.counts),
                )
            )
            poller.poll(50)

    def close(self) -> None:
        if hasattr(self, "scene"):
            self.scene.close()
        super().close()


if __name__ == "__main__":
    raise SystemExit(service_main(Interaction))
