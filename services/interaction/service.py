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
Every socket is read through :func:`services.inbox.decoded`: a malformed message is skipped.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import zmq

from protocol import config as cfg
from protocol import messages as M
from protocol.dataset import open_dataset
from protocol.transport import drain
from services.inbox import decoded
from services.interaction import transforms as T
from services.interaction.bindings import map_event
from services.interaction.measure import Measurements, measurement_label, point_record
from services.interaction.picking import CloudIndex, first_on_ray, nearest
from services.launcher.service_base import Service, service_main

LOCAL = ("pick", "grip", "transform", "teleport", "measure_clear")
PICK_RADIUS = 1.0           # world units: a world-coordinate pick snaps at most this far
PICK_RADIUS_PX = 6.0        # pixels: default cone of a ray pick
EYE_HEIGHT = 1.7            # scene units above the picked point after a teleport


def _vec3(v, what: str) -> np.ndarray:
    try:
        a = np.asarray([float(x) for x in v], np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be three numbers.") from None
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be three finite numbers.")
    return a


def _fmt(p) -> str:
    return "(" + ", ".join(f"{float(v):.3f}" for v in p) + ")"


class Interaction(Service):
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

    # ---- picking ------------------------------------------------------------------------------
    def _clouds(self, cloud) -> list[int]:
        if cloud is None:
            return list(range(len(self.datasets)))
        c = int(cloud)
        if not 0 <= c < len(self.datasets):
            raise ValueError(f"there is no cloud {cloud} (this run has {len(self.datasets)}: 0..{len(self.datasets) - 1}).")
        return [c]

    def _nodes(self, c: int, scope: str) -> np.ndarray:
        if scope == "all":
            return self.index[c].candidates(None)
        if scope != "resident":
            raise ValueError(f"scope must be resident or all, not {scope!r}.")
        r = self.resident.get(c)
        if r is None or len(r) == 0:
            raise ValueError(f"render has reported no resident nodes of cloud {c} yet (try scope all).")
        return self.index[c].candidates(r)

    def _record(self, hit, how: str, t0: float) -> dict:
        self.selected = hit.cloud
        rec = point_record(self.state.new_point_id(), hit, self.index[hit.cloud].unit, self.models[hit.cloud], how)
        rec["pick_ms"] = round((time.perf_counter() - t0) * 1e3, 3)
        rec["nodes_read"] = hit.nodes_read
        self.state.add_point(rec)
        self.counts["picks"] += 1
        self.counts["pick_ms"] = rec["pick_ms"]
        self.log.info("picked %s: cloud %d node %d %s %s (%s, %.2f ms)", rec["id"], hit.cloud, hit.node,
                      _fmt(hit.world), rec["unit"], how, rec["pick_ms"])
        return rec

    def pick_point(self, xyz, cloud=None, frame: str = "world", radius=None, scope: str = "all") -> dict:
        t0 = time.perf_counter()
        q = _vec3(xyz, "xyz")
        r = PICK_RADIUS if radius is None else float(radius)
        if not r > 0:
            raise ValueError("radius must be a positive number of world units.")
        if frame not in ("world", "scene"):
            raise ValueError(f"frame must be world or scene, not {frame!r}.")
        best = None
        for c in self._clouds(cloud):
            qw = q if frame == "world" else T.to_world(self.models[c], q)
            h = nearest(self.index[c], c, qw, r, self._nodes(c, scope))
            if h is not None and (best is None or h.offset < best.offset):
                best = h
        if best is None:
            unit = self.index[self._clouds(cloud)[0]].unit["name"]
            raise ValueError(f"no data point within {r:g} {unit} of {_fmt(q)} ({frame} coordinates, "
                             f"{'resident nodes' if scope == 'resident' else 'whole dataset'}).")
        return self._record(best, f"pick {frame}", t0)

    def focal_px(self) -> float:
        if self.pose is None:
            raise ValueError("no pose from render yet: give the pick radius in world units (radius).")
        p = np.asarray(self.pose.projs[0], np.float64).reshape(4, 4)
        return float(abs(p[1, 1]) * self.pose.height / 2.0)

    def eye_ray(self) -> tuple[list, list]:
        """The eye centre's line of sight (scene frame): the desktop's and a controller-less pick."""
        if self.pose is None:
            raise ValueError("no pose from render yet: cannot aim a pick.")
        head = np.asarray(self.pose.head, np.float64).reshape(4, 4)
        return head[:3, 3].tolist(), (-head[:3, 2]).tolist()

    def pick_ray(self, origin, direction, frame: str = "scene", radius=None, radius_px=None,
                 scope: str = "resident", cloud=None, how: str = "ray") -> dict:
        t0 = time.perf_counter()
        o, d = _vec3(origin, "origin"), _vec3(direction, "direction")
        if not np.linalg.norm(d) > 0:
            raise ValueError("direction must not be zero.")
        if radius is None and radius_px is None:
            radius_px = PICK_RADIUS_PX
        r = 0.0 if radius is None else float(radius)
        tan_px = 0.0 if radius_px is None else float(radius_px) / self.focal_px()
        if r < 0 or tan_px < 0:
            raise ValueError("pick radii must not be negative.")
        if frame not in ("world", "scene"):
            raise ValueError(f"frame must be world or scene, not {frame!r}.")
        best, best_t = None, math.inf
        for c in self._clouds(cloud):
            if frame == "scene":
                ow, dw, k = T.ray_to_world(self.models[c], o, d)
            else:
                ow, dw, k = o, d / np.linalg.norm(d), 1.0
            h = first_on_ray(self.index[c], c, ow, dw, r, tan_px, self._nodes(c, scope))
            if h is not None and h.t / k < best_t:
                best, best_t = h, h.t / k
        if best is None:
            what = f"{radius_px:g} px" if radius_px is not None else ""
            what += (" + " if what and r else "") + (f"{r:g} world units" if r else "")
            raise ValueError(f"no data point within {what} of the ray from {_fmt(o)} along {_fmt(d)} "
                             f"({frame} coordinates, {'resident nodes' if scope == 'resident' else 'whole dataset'}).")
        return self._record(best, how, t0)

    def measure(self, a, b) -> dict:
        pa = self.state.point(a)
        unit = self.index[pa["cloud"]].unit
        m = self.state.measure(a, b, [ix.scale for ix in self.index], self.models)
        if unit["metres"]:
            m["metres_per_unit"] = unit["metres"]
            for k in ("horizontal", "vertical", "slope"):
                m[f"{k}_m"] = m[k] * unit["metres"]
        self.state.list[-1] = m
        self.state.save()
        self.counts["measurements"] = len(self.state.list)
        return m

    # ---- transforms and navigation -----------------------------------------------------------------
    def transform(self, cloud, scale=None, rotate_z=None, pivot=None, reset: bool = False, matrix=None,
                  stream: bool = False) -> dict:
        """Scale/rotate (or set, or reset) a cloud's model matrix, publish it and save it.

        A one-off transform (a key, the API) is saved at once: a kill right after it must not
        bring the old matrix back. ``stream`` (a drag, the trackpad: many a second) is saved at
        most twice a second, and on close."""
        (c,) = self._clouds(cloud)
        if matrix is not None:
            new = T.as_matrix(matrix)
        else:
            new = self.initial[c].copy() if reset else self.models[c]
            if scale is not None or rotate_z:
                ds = self.datasets[c].meta
                new = T.compose(new, scale=None if scale is None else float(scale),
                                rotate={"z": float(rotate_z)} if rotate_z else None,
                                pivot=None if pivot is None else _vec3(pivot, "pivot"),
                                bbox=(ds.bbox_min, ds.bbox_max))
        self.models[c] = new
        if np.array_equal(new, self.initial[c]):
            self.state.models.pop(str(c), None)
        else:
            self.state.models[str(c)] = new.ravel().tolist()
        self._models_dirty = True
        self.save_models(force=not stream)
        self.publish(M.Action("cloud_transform", {"cloud": c, "matrix": new.ravel().tolist()}))
        self.counts["transforms"] += 1
        ds = self.datasets[c].meta
        centre = T.centre(new, ds.bbox_min, ds.bbox_max)
        self.log.info("cloud %d: scale %.4g, centre %s", c, T.uniform_scale(new), _fmt(centre))
        return {"cloud": c, "matrix": new.ravel().tolist(), "scale": T.uniform_scale(new),
                "rotate_z_deg": math.degrees(math.atan2(new[1, 0], new[0, 0])), "centre": centre.tolist()}

    def navigate(self, translate=None, yaw=None, teleport=None, reset: bool = False) -> dict:
        args: dict = {}
        t = np.zeros(3) if translate is None else _vec3(translate, "translate")
        if teleport is not None:
            if self.pose is None:
                raise ValueError("no pose from render yet: cannot teleport.")
            head = np.asarray(self.pose.head, np.float64).reshape(4, 4)
            t = t + _vec3(teleport, "teleport") - head[:3, 3]
        if np.any(t):
            args["translate"] = t.tolist()
        if yaw:
            args["yaw"] = float(yaw)
        if reset:
            args["reset"] = True
        if not args:
            raise ValueError("navigate needs translate, yaw, teleport or reset.")
        self.publish(M.Action("navigate", args))
        return args

    def save_models(self, force: bool = False) -> None:
        now = time.monotonic()
        if self._models_dirty and (force or now - self._models_saved >= 0.5):
            self.state.save()
            self._models_dirty, self._models_saved = False, now

    def republish(self) -> None:
        """Transformed clouds' matrices, every second: a restarted render or lod catches up."""
        for c, m in enumerate(self.models):
            if not np.array_equal(m, self.initial[c]):
                self.send(self.pub, M.Action("cloud_transform", {"cloud": c, "matrix": m.ravel().tolist()}))

    def overlay(self) -> M.Overlay:
        """What render draws: every picked point (world, its cloud) and a line per measurement."""
        ids = list(self.state.points)
        at = {pid: i for i, pid in enumerate(ids)}
        pts = self.state.points
        clouds = np.array([int(pts[i]["cloud"]) for i in ids], np.int32)
        world = np.array([[float(v) for v in pts[i]["world"]] for i in ids], np.float64).reshape(-1, 3)
        shown = [m for m in self.state.list if m.get("a") in at and m.get("b") in at]
        seg = np.array([(at[m["a"]], at[m["b"]]) for m in shown], np.int32).reshape(-1, 2)
        return M.Overlay(self._overlay_seq, clouds.tobytes(), world.tobytes(), seg.tobytes(),
                         [measurement_label(m) for m in shown])

    def publish_overlay(self, force: bool = False) -> None:
        """The overlay when the points or measurements changed (cheap check: ids and count), or
        with ``force`` (every second: a restarted render catches up)."""
        key = (tuple(self.state.points), len(self.state.list))
        if key != self._overlay_key:
            self._overlay_key = key
            self._overlay_seq += 1
        elif not force:
            return
        self.send(self.pub, self.overlay())

    # ---- API commands -------------------------------------------------------------------------
    def command(self, env, cmd: M.Command) -> None:
        a = cmd.args
        try:
            if cmd.name == "measure_pick":
                out = self.pick_point(a.get("xyz"), a.get("cloud"), a.get("frame") or "world", a.get("radius"),
                                      a.get("scope") or "all")
            elif cmd.name == "measure_ray":
                out = self.pick_ray(a.get("origin"), a.get("direction"), a.get("frame") or "scene", a.get("radius"),
                                    a.get("radius_px"), a.get("scope") or "resident", a.get("cloud"), how="api ray")
            elif cmd.name == "measure_distance":
                out = self.measure(a.get("a"), a.get("b"))
            elif cmd.name == "measure_list":
                out = {"points": list(self.state.points.values()), "measurements": list(self.state.list),
                       "pending": self.state.pending}
            elif cmd.name == "measure_clear":
                out = {"cleared": self.state.clear()}
                self.counts["measurements"] = 0
            elif cmd.name == "transform":
                out = self.transform(a.get("cloud", 0), a.get("scale"), a.get("rotate_z"), a.get("pivot"),
                                     bool(a.get("reset")), a.get("matrix"))
            elif cmd.name == "navigate":
                out = self.navigate(a.get("translate"), a.get("yaw"), a.get("teleport"), bool(a.get("reset")))
            else:
                raise ValueError(f"interaction has no command {cmd.name!r}.")
        except (ValueError, TypeError, KeyError, np.linalg.LinAlgError) as exc:
            self.reply(env, cmd.name, error=str(exc) or exc.__class__.__name__)
            return
        self.reply(env, cmd.name, out)

    # ---- the loop -----------------------------------------------------------------------------
    def run(self) -> None:
        poller = zmq.Poller()
        poller.register(self.events, zmq.POLLIN)
        poller.register(self.control, zmq.POLLIN)
        self.republish()
        while not self.stopping:
            # control carries config/stop/commands and relayed API input events
            for env, msg in decoded(drain(self.control, on_error=lambda e: self.log.warning("bad control message: %s", e)),
                                    self.log):
                if isinstance(msg, M.InputEvent):
                    self.handle(msg)
                else:
                    self._control_msg(env, msg)
            for env, msg in decoded(drain(self.events, on_error=lambda e: self.log.warning("bad message: %s", e)),
                                    self.log):
                if isinstance(msg, M.Pose):
                    self.pose = msg
                elif isinstance(msg, M.Resident):
                    keys = np.r_[M.arr(msg.keys, np.uint64), M.arr(msg.stale, np.uint64)]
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

    def _control_msg(self, env, msg) -> None:
        if isinstance(msg, M.Config):
            try:
                self.config.update(cfg.validate({k: v for k, v in msg.values.items() if k in cfg.BY_NAME}))
            except (cfg.ConfigError, ValueError, TypeError) as exc:
                self.log.warning("skipped a config from %s: %s", env.sender or "?", exc)
        elif isinstance(msg, M.Stop) and msg.target in ("*", self.name):
            self.stopping = True
        elif isinstance(msg, M.Command) and msg.target == self.name:
            self.command(env, msg)

    def close(self) -> None:
        if hasattr(self, "state"):
            self.save_models(force=True)
        for ds in getattr(self, "datasets", []):
            ds.close()
        super().close()


if __name__ == "__main__":
    raise SystemExit(service_main(Interaction))
