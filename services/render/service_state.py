"""The render service's CPU-side state: which nodes are on the GPU, eye matrices, the rig.

Kept apart from the loop so it can be tested without a GL context. Residency keys are
``node_keys(cloud, node)`` (cloud in the high 32 bits), the same int the pipeline is keyed by.
GPU memory is bounded by ``gpu_memory_points``: before an upload that would exceed it, the least
recently drawn nodes that are not in the current draw list are evicted.
"""
from __future__ import annotations

import math

import numpy as np


class Residency:
    def __init__(self):
        self.count: dict[int, int] = {}
        self.scheme: dict[int, str] = {}
        self.last_drawn: dict[int, int] = {}
        self.points = 0
        self.changed = True

    def __len__(self) -> int:
        return len(self.count)

    def add(self, key: int, count: int, scheme: str, frame: int) -> None:
        self.points += count - self.count.get(key, 0)
        self.count[key] = count
        self.scheme[key] = scheme
        self.last_drawn[key] = frame
        self.changed = True

    def remove(self, key: int) -> None:
        if key in self.count:
            self.points -= self.count.pop(key)
            self.scheme.pop(key, None)
            self.last_drawn.pop(key, None)
            self.changed = True

    def make_room(self, pipe, incoming: int, capacity: int, keep: set, replacing: int | None = None) -> int:
        """Evict least recently drawn nodes not in ``keep`` until ``incoming`` points fit: in the
        point total, and (when the pipeline reports ``pool_stats()["largest_free"]``: its
        RangeAllocator needs one contiguous range) in one free range. ``replacing``: the key being
        uploaded again; its own points leave the total when the upload replaces it."""
        own = self.count.get(replacing, 0) if replacing is not None else 0

        def contiguous() -> bool:
            stats = getattr(pipe, "pool_stats", None)
            if not callable(stats):
                return True
            try:
                largest = stats().get("largest_free")
            except Exception:
                return True
            # a same-count re-upload of a resident key goes back into its own range
            return largest is None or largest >= incoming or (own and own >= incoming)

        if self.points - own + incoming <= capacity and contiguous():
            return 0
        evicted = 0
        for key in sorted(self.count, key=self.last_drawn.__getitem__):
            if self.points - own + incoming <= capacity and contiguous():
                break
            if key in keep or key == replacing:
                continue
            pipe.evict(key)
            self.remove(key)
            evicted += 1
        return evicted

    def drawable(self, keys: np.ndarray, sizes: np.ndarray, frame: int) -> tuple[list, list]:
        """The resident part of a draw list, in its order."""
        out_k, out_s = [], []
        for k, s in zip(keys.tolist(), sizes.tolist()):
            if k in self.count:
                out_k.append(k)
                out_s.append(s)
                self.last_drawn[k] = frame
        return out_k, out_s

    def keys_in(self, scheme: str) -> np.ndarray:
        return np.array([k for k, s in self.scheme.items() if s == scheme], np.uint64)

    def keys_not_in(self, scheme: str) -> np.ndarray:
        return np.array([k for k, s in self.scheme.items() if s != scheme], np.uint64)

    def keys_of_cloud(self, cloud: int) -> list[int]:
        return [k for k in self.count if (k >> 32) == cloud]


def eye_views(hmd, head: np.ndarray):
    """Per eye: scene-to-eye view (float64), OpenGL projection, tangents."""
    views = [np.linalg.inv(head @ hmd.eye_to_head(e)) for e in (0, 1)]
    return views, [hmd.projection(e) for e in (0, 1)], [tuple(hmd.tangents(e)) for e in (0, 1)]


def rig_navigate(rig: np.ndarray, args: dict, pivot=None) -> np.ndarray:
    """Apply a ``navigate`` action: translate (scene units) then turn about z (degrees).

    The turn is in place: about the vertical through ``pivot``, the head's position in the scene
    (``(rig @ hmd head)[:3, 3]``; a simulated or desktop head lives in scene coordinates, far from
    the rig's own origin). Without a pivot it turns about the rig's translation."""
    out = np.asarray(rig, np.float64).reshape(4, 4).copy()
    t = np.asarray(args.get("translate", (0, 0, 0)), np.float64).reshape(3)
    yaw = math.radians(float(args.get("yaw", 0.0)))
    if not (np.isfinite(t).all() and math.isfinite(yaw)):
        raise ValueError("navigate: translate and yaw must be finite")
    if yaw:
        r = np.eye(4)
        c, s = math.cos(yaw), math.sin(yaw)
        r[:2, :2] = [[c, -s], [s, c]]
        pivot = out[:3, 3].copy() if pivot is None else np.asarray(pivot, np.float64).reshape(3).copy()
        out[:3, 3] -= pivot
        out = r @ out
        out[:3, 3] += pivot
    out[:3, 3] += t
    if args.get("reset"):
        out = np.eye(4)
    return out


#: in the run directory: where the viewer stands (rig, and the simulated head's pose or path),
#: so a restarted render puts the viewer back where the dead one left them
VIEW_FILE = "render_view.json"


def view_state(rig: np.ndarray, hmd, path: dict | None) -> dict:
    """The viewer's place as JSON: the rig, and for a simulated/desktop head its set pose or the
    path it plays (``path``: spec, speed, loop and the wall-clock time the path's t = 0 was)."""
    out: dict = {"rig": np.asarray(rig, np.float64).ravel().tolist()}
    if path is not None:
        out["path"] = dict(path)
    else:
        pose = getattr(hmd, "_pose", None)
        if pose is not None and getattr(hmd, "_path", None) is None:
            pos, yaw, pitch = pose
            out["pose"] = {"position": [float(v) for v in np.asarray(pos, np.float64).reshape(3)],
                           "yaw": float(yaw), "pitch": float(pitch)}
    return out


def write_view(run_dir, state: dict) -> None:
    """Atomically (temp file + os.replace): a reader never sees half a file."""
    import json
    import os
    path = os.path.join(run_dir, VIEW_FILE)
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "w") as f:
        json.dump(state, f)
    os.replace(tmp, path)


def restore_view(run_dir, hmd, log=None) -> tuple[np.ndarray, dict | None]:
    """``(rig, path)`` from the view file, applying its pose or path to ``hmd``; the identity rig
    and no path when there is no file (the first start) or it does not read."""
    import json
    import os
    import time
    rig, path = np.eye(4), None
    try:
        with open(os.path.join(run_dir, VIEW_FILE)) as f:
            state = json.load(f)
    except FileNotFoundError:
        return rig, path
    except (OSError, ValueError) as exc:
        if log:
            log.warning("ignored the saved view: %s", exc)
        return rig, path
    try:
        r = np.asarray(state.get("rig", np.eye(4).ravel()), np.float64).reshape(4, 4)
        if not np.isfinite(r).all():
            raise ValueError("the saved rig is not finite")
        if hasattr(hmd, "set_pose"):
            if state.get("path"):
                p = state["path"]
                hmd.play_path(str(p["spec"]), float(p.get("speed", 1.0)), bool(p.get("loop", True)))
                if hasattr(hmd, "_path_t0"):     # the path goes on where it was, not from its start
                    hmd._path_t0 = time.monotonic() - (time.time() - float(p["t0_wall"]))
                path = dict(p)
            elif state.get("pose"):
                p = state["pose"]
                hmd.set_pose(p["position"], float(p.get("yaw", 0.0)), float(p.get("pitch", 0.0)))
        rig = r
    except (ValueError, TypeError, KeyError, OSError) as exc:
        if log:
            log.warning("ignored the saved view: %s", exc)
        return np.eye(4), None
    return rig, path


def apply_cloud_model(pipe, keys, model: np.ndarray) -> bool:
    """Give a cloud's resident nodes a new float64 model matrix (a ``cloud_transform`` action)
    through the pipeline's ``set_model(keys, model)`` (both pipelines have one; nodes uploaded
    later get the matrix with their upload). False when the pipeline cannot move resident nodes."""
    setter = getattr(pipe, "set_model", None)
    if not callable(setter):
        return False
    setter(list(keys), np.asarray(model, np.float64).reshape(4, 4))
    return True


def rig_event_value(rig: np.ndarray, kind: str, value: list) -> list:
    """An HMD input event's value with its controller ray (if any) moved by the rig into the scene.

    A trigger press from the openvr backend carries ``[pressed, ox, oy, oz, dx, dy, dz]`` in the
    tracking space turned z-up (the frame of ``FramePose.head``); the scene frame the interaction
    service picks in is the rig's on top of that: ``origin' = rig @ origin``, ``dir' = R(rig) @ dir``.
    Values without a ray pass through unchanged.
    """
    if kind != "button" or len(value) < 7:
        return list(value)
    return [float(value[0]), *rig_ray(rig, (value[1:4], value[4:7])), *map(float, value[7:])]


def rig_ray(rig: np.ndarray, ray) -> list[float]:
    """A controller ray (origin xyz, direction xyz) from the tracking frame turned z-up (the frame
    of ``FramePose.head``) into the scene: ``origin' = rig @ origin``, ``dir' = R(rig) @ dir``,
    unit length again where it has one. Six floats."""
    o, d = (np.asarray(v, np.float64).reshape(3) for v in ray)
    r = np.asarray(rig, np.float64).reshape(4, 4)
    d = r[:3, :3] @ d
    n = float(np.linalg.norm(d))
    return [*map(float, r[:3, :3] @ o + r[:3, 3]), *map(float, d / n if n > 0 else d)]


def overlay_scene(clouds, world, models) -> np.ndarray:
    """Picked points (``overlay`` message: float64 world coordinates of their clouds) in the scene,
    through each cloud's float64 model matrix; a point of an unknown cloud stays where it is."""
    clouds = np.asarray(clouds, np.int64).reshape(-1)
    w = np.asarray(world, np.float64).reshape(-1, 3)
    if len(clouds) != len(w):
        raise ValueError(f"overlay: {len(clouds)} clouds for {len(w)} points.")
    out = w.copy()
    for c in np.unique(clouds):                  # a handful of clouds, not a loop over points
        if 0 <= c < len(models):
            m = np.asarray(models[c], np.float64).reshape(4, 4)
            sel = clouds == c
            out[sel] = w[sel] @ m[:3, :3].T + m[:3, 3]
    return out
