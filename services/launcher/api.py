"""The public socket API, served by the launcher: JSON requests over a ROUTER, tolerant dispatch.

A request is one JSON envelope (``{"type": "status", "id": "1", "body": {...}}``, ``v`` optional);
the reply has type ``<type>_reply``, the same id and ``status`` ok or error with a one-sentence
``error``. Malformed JSON, a wrong major version, an unknown type, a missing or bad field: each
gets an error reply and the launcher carries on. Requests that need render (screenshot, pose,
head path) are forwarded as ``command`` on ``control`` and answered when render replies (or with
an error after a timeout), and so are those the interaction service answers (``measure_*``,
``transform``, ``navigate``: it holds the picked points, measurements and cloud transforms); ``stats`` is answered when N more frames have been seen. REQ and DEALER
clients both work (the ROUTER keeps whatever frames precede the payload).
"""
from __future__ import annotations

import base64
import io
import logging
import math
import os
import time

from protocol import config as cfg
from protocol import api as A
from protocol import codec
from protocol import messages as M
from protocol.envelope import Envelope, ProtocolError, from_json, reply_to, to_json
from services.runtime.transport import send
from services.launcher.stats import summarize

_log = logging.getLogger("launcher")

KNOWN = A.API_REQUESTS


def reply(sock, request: dict, body: dict | None = None, error: str | None = None) -> None:
    env = request["env"]
    out = reply_to(env, body, sender="launcher", error=error)
    try:
        payload = to_json(out)
    except (ProtocolError, TypeError, ValueError) as exc:
        payload = to_json(reply_to(env, None, sender="launcher", error=f"reply not encodable: {exc}"))
    sock.send_multipart(list(request["prefix"]) + [payload])
    request["answered"] = True          # a handler that fails after this must not answer twice


def _clean(v):
    return None if isinstance(v, float) and not math.isfinite(v) else v


def handle(launcher, frames: list[bytes]) -> None:
    prefix, payload = frames[:-1], frames[-1]
    try:
        env = from_json(payload)
    except ProtocolError as exc:
        bad = Envelope(type="error", id="")
        reply(launcher.api, {"prefix": prefix, "env": bad}, error=str(exc))
        return
    request = {"prefix": prefix, "env": env}
    if env.type not in KNOWN:
        reply(launcher.api, request, error=f"unknown request type {env.type!r} (known: {', '.join(KNOWN)}).")
        return
    try:
        msg = codec.decode(env)
        _dispatch(launcher, request, msg)
    except (ProtocolError, cfg.ConfigError, ValueError, TypeError, KeyError) as exc:
        if not request.get("answered"):
            reply(launcher.api, request, error=str(exc) or exc.__class__.__name__)
    except Exception as exc:        # a bug of ours: the caller gets an answer, the run keeps serving
        _log.exception("API request %r failed", env.type)
        if not request.get("answered"):
            reply(launcher.api, request, error=f"the launcher could not answer {env.type!r} "
                                               f"({exc.__class__.__name__}: {exc}); see pcvr.log.")


def _dispatch(launcher, request: dict, msg) -> None:
    r = lambda body=None, error=None: reply(launcher.api, request, body, error)
    if isinstance(msg, A.StatusRequest):
        r(status(launcher))
    elif isinstance(msg, A.ConfigGet):
        if msg.key is None:
            r({"values": {k: _clean(v) for k, v in launcher.config.items()}, "seq": launcher.config_seq})
        elif msg.key not in cfg.BY_NAME:
            r(error=f"unknown config key {msg.key!r}.")
        else:
            k = cfg.BY_NAME[msg.key]
            r({"key": msg.key, "value": _clean(launcher.config[msg.key]), "default": _clean(k.default),
               "help": k.help, "choices": list(k.choices), "lo": k.lo, "hi": k.hi})
    elif isinstance(msg, A.ConfigSet):
        if not isinstance(msg.values, dict) or not msg.values:
            raise ValueError("config_set needs 'values': a non-empty object of key: value.")
        changed = launcher.set_config(msg.values)
        r({"changed": {k: _clean(v) for k, v in changed.items()}, "seq": launcher.config_seq})
    elif isinstance(msg, A.PoseSet):
        pos = [float(v) for v in msg.position]
        if len(pos) != 3:
            raise ValueError("pose_set needs 'position': three numbers.")
        launcher.forward("render", "pose_set", {"position": pos, "yaw": float(msg.yaw), "pitch": float(msg.pitch)}, request)
    elif isinstance(msg, A.PathPlay):
        path = msg.path
        if os.path.isfile(path):
            path = os.path.abspath(path)
        launcher.forward("render", "path_play", {"path": path, "speed": float(msg.speed), "loop": bool(msg.loop)}, request)
    elif isinstance(msg, A.StatsRequest):
        n = int(msg.frames)
        if not 1 <= n <= 20000:
            raise ValueError("stats needs 'frames' between 1 and 20000.")
        if msg.past and not launcher.frames:
            r({"frames": 0, "frame": frame_state(launcher)})    # nothing seen yet: nothing to wait for
            return
        start = launcher.frames_seen - (min(n, len(launcher.frames)) if msg.past else 0)
        launcher.waiting_stats.append({**request, "frames": n if not msg.past else min(n, len(launcher.frames)),
                                       "from": start, "t0": time.monotonic(), "deadline": time.monotonic() + 10.0 + n / 10.0})
    elif isinstance(msg, A.ScreenshotRequest):
        if msg.eye not in ("left", "right"):
            raise ValueError("screenshot needs 'eye': left or right.")
        launcher.forward("render", "screenshot", {"eye": msg.eye}, request)
    elif isinstance(msg, A.InputRequest):
        send(launcher.control, M.InputEvent("api", str(msg.kind), str(msg.code), list(msg.value)), sender="launcher")
        r({"sent": True})
    elif msg.TYPE in A.INTERACTION_REQUESTS:
        # picking, measuring, transforms: the interaction service owns the data and the state
        launcher.forward("interaction", msg.TYPE, codec.body_of(msg), request)
    elif isinstance(msg, A.ShutdownRequest):
        r({"stopping": True})
        launcher.stopping = True


def finish_command(launcher, request: dict, env: Envelope) -> None:
    if not env.ok:
        reply(launcher.api, request, error=env.error or "the service reported an error")
        return
    result = dict(env.body.get("result", {}))
    if "rgba" in result:
        from PIL import Image
        img = Image.frombytes("RGBA", (int(result["width"]), int(result["height"])), result.pop("rgba"))
        buf = io.BytesIO()
        img.save(buf, format="PNG")
        result["png_base64"] = base64.b64encode(buf.getvalue()).decode()
        result["format"] = "png"
    reply(launcher.api, request, result)


def check_stats(launcher) -> None:
    now = time.monotonic()
    keep = []
    for req in launcher.waiting_stats:
        got = launcher.frames_seen - req["from"]
        if got >= req["frames"] and req["frames"] > 0:
            frames = list(launcher.frames)[-req["frames"]:]
            secs = frames[-1][0] - frames[0][0] if len(frames) > 1 else None
            body = summarize([f for _, f in frames], secs * len(frames) / max(len(frames) - 1, 1) if secs else None)
            body["frame"] = frame_state(launcher)
            reply(launcher.api, req, body)
        elif now > req["deadline"]:
            reply(launcher.api, req, error=f"only {got} of {req['frames']} frames arrived in time (is render running?).")
        else:
            keep.append(req)
    launcher.waiting_stats = keep


#: the dynamic budget controller's state, as lod reports it in its heartbeat counters
BUDGET_KEYS = ("budget", "dynamic_budget", "target_fps", "target_ms", "setpoint_ms", "frame_ms", "frame_ms_avg",
               "late_frames", "budget_cuts")


def frame_state(launcher) -> dict:
    """The dynamic budget controller's state (``status.frame``, ``stats.frame``).

    Read from lod's latest heartbeat counters (lod owns the controller); while lod is starting
    or restarting, the configured values (``source``: ``config``) and null for the measured ones.
    """
    lod = launcher.sup.children.get("lod")
    counters = lod.counters if lod is not None and lod.ready else {}
    if "budget" in counters:
        out = {k: _clean(counters.get(k)) for k in BUDGET_KEYS}
        out["source"] = "lod"
        out["age_s"] = round(time.monotonic() - lod.last_beat, 3)
        return out
    cfgv = launcher.config
    out = {k: None for k in BUDGET_KEYS}
    out.update(budget=int(cfgv["budget"]), dynamic_budget=bool(cfgv["dynamic_budget"]),
               target_fps=float(cfgv["target_fps"]), target_ms=1000.0 / float(cfgv["target_fps"]),
               source="config", age_s=None)
    return out


def status(launcher) -> dict:
    recent = [f for _, f in list(launcher.frames)[-90:]]
    return {
        "run_id": launcher.run_id, "run_dir": str(launcher.run_dir), "uptime_s": time.monotonic() - launcher.started,
        "hmd": launcher.info.hmd, "datasets": launcher.datasets, "pool": launcher.pool_spec.to_dict(),
        "services": launcher.sup.status(), "config_seq": launcher.config_seq,
        "frames": launcher.frames_seen, "recent": summarize(recent) if recent else {"frames": 0},
        "frame": frame_state(launcher),
        "head": launcher.last_pose.get("head") if launcher.last_pose else None,
        "scene": launcher.info.scene,
    }
