"""The interaction service (paper section 3.4): input events in, actions out; picking, measuring,
cloud transforms.

Inputs are HMD controller and desktop keyboard/mouse events (published by render on
``render_pub``) and events sent through the socket API (``send_input``, relayed by the launcher on
``control``). :func:`map_event` turns one event into zero or more actions. Most are published on
``interaction_pub``: ``navigate`` (render moves the rig), ``set_config`` (the launcher validates
and publishes the change to everyone), ``shutdown``, ``cloud_transform`` (render and lod take the
new float64 model matrix: drawing and culling follow), and ``overlay`` (the picked points and
measurements render draws, on every change and every second). Some are handled here first (``LOCAL``):
``pick`` (trigger: snap the controller's or the eye centre's ray to a data point; the second
trigger measures from the first), ``grip`` (held: moves scale and rotate the selected cloud),
``transform``, ``teleport``, ``measure_clear``.

API requests that need data (``measure_pick``, ``measure_ray``, ``measure_distance``,
``measure_list``, ``measure_clear``, ``transform``, ``navigate``) arrive as ``command`` on
``control`` and are answered with ``command_reply``. Picking reads the memory-mapped dataset in
this process (:mod:`services.interaction.picking`), so render's 90 Hz loop never waits for it.
State (points, measurements, transforms) is saved in the run dir; a restarted interaction keeps
it, and the transforms are published again every second so a restarted render or lod gets them.

Bindings (the existing ones stay): trigger / ``m`` pick (second: measure), ``n`` clear the
measurements, grip held (or ``g`` held) + trackpad / mouse drag: rotate about z and scale the
selected cloud (the cloud of the last picked point), ``[`` ``]`` rotate it by 15 degrees, ``=``
``-`` scale it by 1.25, ``t`` teleport above the last picked point (:mod:`services.interaction.bindings`).
A one-off transform is saved at once; a drag or trackpad stream at most twice a second.
Every socket is read through :func:`services.runtime.transport.receive`: a malformed message is skipped.

This module holds the process: its sockets and state, the input events and the loop. The rest
are mix-ins of :class:`Interaction`: picking and measuring (:mod:`services.interaction.measuring`),
cloud transforms and navigation (:mod:`services.interaction.cloud_moves`), the overlay
(:mod:`services.interaction.overlay`) and the API commands (:mod:`services.interaction.commands`).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import zmq

from protocol import messages as M
from protocol.dataset import open_dataset
from services.runtime.transport import receive
from services.interaction import transforms as T
from services.interaction.bindings import map_event
from services.interaction.cloud_moves import CloudMoves
from services.interaction.commands import ApiCommands
from services.interaction.measure import Measurements
from services.interaction.measuring import Measuring
from services.interaction.overlay import OverlayPublisher
from services.interaction.picking import CloudIndex
from services.runtime.service import Service, service_main

LOCAL = ("pick", "grip", "transform", "teleport", "measure_clear")
EYE_HEIGHT = 1.7            # scene units above the picked point after a teleport


class Interaction(ApiCommands, Measuring, CloudMoves, OverlayPublisher, Service):
    name = "interaction"

    def __init__(self, run_dir: str):
        super().__init__(run_dir)
        self.events = self.socket(zmq.SUB, connect="render_pub",
                                  subscribe=(M.InputEvent.TYPE, M.Pose.TYPE, M.Resident.TYPE), hwm=200)
        self.control.setsockopt(zmq.SUBSCRIBE, M.InputEvent.TYPE.encode())
        self.pub = self.socket(zmq.PUB, bind="interaction_pub")
        scene = self.info.scene
        lo, hi = scene.get("bbox_min", [0, 0, 0]), scene.get("bbox_max", [50, 50, 0])
        self.step = max(0.5, 0.02 * max(h - l for l, h in zip(lo, hi)))
        self.datasets = [open_dataset(p) for p in self.info.datasets]
        self.index = [CloudIndex(ds) for ds in self.datasets]
        self.initial = [np.asarray(m, np.float64).reshape(4, 4) for m in scene.get("models", [])]
        self.initial += [np.eye(4)] * (len(self.datasets) - len(self.initial))
        self.state = Measurements(Path(run_dir) / "interaction.json")
        self.models = [np.asarray(self.state.models[str(c)], np.float64).reshape(4, 4)
                       if str(c) in self.state.models else m.copy() for c, m in enumerate(self.initial)]
        self.resident: dict[int, np.ndarray] = {}
        self.pose: M.Pose | None = None
        self.grip = False
        self.selected = 0
        self.counts = {"events": 0, "actions": 0, "picks": 0, "measurements": len(self.state.list),
                       "transforms": 0, "pick_ms": 0.0}
        self._last_republish = 0.0
        self._overlay_key = None
        self._overlay_seq = 0
        self._models_dirty = False
        self._models_saved = 0.0

    # ---- events -------------------------------------------------------------------------------
    def handle(self, ev) -> None:
        if not isinstance(ev, M.InputEvent):
            return
        self.counts["events"] += 1
        try:
            actions = map_event(ev, self.config, self.step, self.grip)
        except (ValueError, TypeError, AttributeError) as exc:     # e.g. a value that is no number
            self.log.warning("skipped a malformed input event from %s: %s", ev.source, exc)
            return
        for action in actions:
            if action.name in LOCAL:
                try:
                    self.local(action)
                except (ValueError, TypeError, KeyError, IndexError, np.linalg.LinAlgError) as exc:
                    self.log.info("%s %s %s: %s", ev.source, ev.kind, ev.code, exc)
                continue
            self.publish(action)
            self.log.info("%s %s %s -> %s %s", ev.source, ev.kind, ev.code, action.name, action.args)

    def publish(self, action: M.Action) -> None:
        self.send(self.pub, action)
        self.counts["actions"] += 1

    def local(self, action: M.Action) -> None:
        a = action.args
        if action.name == "grip":
            self.grip = bool(a.get("held"))
        elif action.name == "pick":
            if "ray" in a:
                origin, direction = a["ray"][:3], a["ray"][3:6]
            else:
                origin, direction = self.eye_ray()
            rec = self.pick_ray(origin, direction, how=f"trigger ({a.get('source', '')})")
            pending = self.state.pending
            if pending and pending in self.state.points and pending != rec["id"]:
                m = self.measure(pending, rec["id"])
                self.state.pending = None
                self.log.info("measured %s: slope %.4f %s (horizontal %.4f, vertical %.4f)", m["id"], m["slope"],
                              m["unit"], m["horizontal"], m["vertical"])
            else:
                self.state.pending = rec["id"]
        elif action.name == "measure_clear":
            self.state.clear()
            self.counts["measurements"] = 0
        elif action.name == "transform":
            self.transform(self.selected, scale=a.get("scale"), rotate_z=a.get("rotate_z"),
                           stream=bool(a.get("stream")))
        elif action.name == "teleport":
            target = self.state.points.get(self.state.pending or "") or (
                self.state.points[list(self.state.points)[-1]] if self.state.points else None)
            if target is None:
                raise ValueError("pick a point first (trigger or m), then teleport to it.")
            scene = T.to_scene(self.models[target["cloud"]], target["world"])
            self.navigate(teleport=(scene + [0.0, 0.0, EYE_HEIGHT]).tolist())

    # ---- the loop -----------------------------------------------------------------------------
    def run(self) -> None:
        poller = zmq.Poller()
        poller.register(self.events, zmq.POLLIN)
        poller.register(self.control, zmq.POLLIN)
        self.republish()
        while not self.stopping:
            # control carries config/stop/commands and relayed API input events
            for env, msg in self.poll_control():
                if isinstance(msg, M.InputEvent):
                    self.handle(msg)
                elif isinstance(msg, M.Command):
                    self.command(env, msg)
            for _, msg in receive(self.events, self.log):
                if isinstance(msg, M.Pose):
                    self.pose = msg
                elif isinstance(msg, M.Resident):
                    keys = np.r_[msg.keys, msg.stale]
                    c, n = M.split_keys(keys)
                    self.resident = {int(ci): n[c == ci] for ci in np.unique(c)}
                else:
                    self.handle(msg)
            now = time.monotonic()
            self.save_models()
            republish = now - self._last_republish >= 1.0
            self.publish_overlay(force=republish)
            if republish:
                self._last_republish = now
                self.republish()
            self.beat(f"listening: {self.counts['events']} events, {self.counts['actions']} actions, "
                      f"{self.counts['picks']} picks", dict(self.counts))
            poller.poll(50)

    def close(self) -> None:
        if hasattr(self, "state"):
            self.save_models(force=True)
        for ds in getattr(self, "datasets", []):
            ds.close()
        super().close()


if __name__ == "__main__":
    raise SystemExit(service_main(Interaction))
