"""The public socket API, served by the launcher: JSON requests over a ROUTER, tolerant dispatch.

A request is one JSON envelope (``{"type": "status", "id": "1", "body": {...}}``, ``v`` optional)
that decodes to a request type of :mod:`protocol.api`; the reply has type ``<type>_reply``, the
same id and ``status`` ok or error with a one-sentence ``error``. Malformed JSON, a wrong major
version, an unknown type, a missing or bad field: each gets an error reply and the launcher
carries on. Requests the launcher answers itself go through :data:`HANDLERS`; the others
(``ANSWERED_BY`` render or interaction) are forwarded as they are, through the
:class:`~services.launcher.command_relay.CommandRelay`, and answered with the service's typed
reply. ``stats`` is answered when N more frames have been seen. REQ and DEALER clients both work
(the ROUTER keeps whatever frames precede the payload).
"""

from __future__ import annotations

import base64
import dataclasses
import io
import json
import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass

from protocol import api as A
from protocol import auth, codec
from protocol import config as cfg
from protocol import messages as M
from protocol.envelope import Envelope, ProtocolError, from_json, to_json
from protocol.head_path import BUILTIN
from services.launcher.stats import summarize
from services.runtime.transport import send

_log = logging.getLogger("launcher")


@dataclass
class ApiRequest:
    """One request on the ROUTER: where its answer goes, the key its answer is signed with (the
    request was signed), and whether it has had one (a handler that fails after answering must not
    answer twice)."""

    prefix: list
    env: Envelope
    answered: bool = False
    key: bytes | None = None


@dataclass
class StatsWait:
    """A ``stats`` request waiting for its frames."""

    request: ApiRequest
    frames: int
    start: int  # frames_seen when it counts from
    deadline: float


def answer(sock, request: ApiRequest, msg=None, error: str | None = None) -> None:
    """Send ``request``'s reply: the typed ``msg``, or one sentence of ``error``."""
    try:
        payload = to_json(codec.reply(request.env, msg, sender="launcher", error=error))
    except (ProtocolError, TypeError, ValueError) as exc:
        payload = to_json(codec.reply(request.env, None, sender="launcher", error=f"reply not encodable: {exc}"))
    sock.send_multipart([*request.prefix, *(auth.sign(request.key, payload) if request.key else [payload])])
    request.answered = True


def _clean(v):
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _refused(payload: bytes) -> Envelope:
    """What a refused request's error reply answers: its type and id when they read, nothing else."""
    try:
        raw = json.loads(payload)
        return Envelope(type=str(raw["type"]), id=str(raw.get("id", "")))
    except Exception:  # anything at all may arrive here: it only names the reply
        return Envelope(type="error")


def handle(launcher, frames: list[bytes], peer: str = "") -> None:
    prefix, signed, payload = auth.split(frames)
    why = launcher.guard.admit(signed, payload, peer)
    if why is not None:
        answer(launcher.api, ApiRequest(prefix, _refused(payload)), error=f"request refused: {why}.")
        return
    key = launcher.guard.key if signed is not None else None
    try:
        env = from_json(payload)
    except ProtocolError as exc:
        answer(launcher.api, ApiRequest(prefix, Envelope(type="error"), key=key), error=str(exc))
        return
    request = ApiRequest(prefix, env, key=key)
    if env.type not in A.BY_TYPE:
        answer(launcher.api, request, error=f"unknown request type {env.type!r} (known: {', '.join(A.BY_TYPE)}).")
        return
    try:
        msg = codec.decode(env)
        if msg.ANSWERED_BY == "launcher":
            reply = HANDLERS[type(msg)](launcher, request, msg)
            if reply is not None:
                answer(launcher.api, request, reply)
        else:
            launcher.relay.forward(msg.ANSWERED_BY, _prepared(msg, launcher.guard.required), request)
    except (ProtocolError, cfg.ConfigError, ValueError, TypeError, KeyError) as exc:
        if not request.answered:
            answer(launcher.api, request, error=str(exc) or exc.__class__.__name__)
    except Exception as exc:  # a bug of ours: the caller gets an answer, the run keeps serving
        _log.exception("API request %r failed", env.type)
        if not request.answered:
            answer(
                launcher.api,
                request,
                error=f"the launcher could not answer {env.type!r} ({exc.__class__.__name__}: {exc}); see pcvr.log.",
            )


def _prepared(msg, remote: bool):
    """A forwarded request as its service must read it. A head path file named relative to the
    caller's directory becomes absolute (render runs elsewhere); on an API reachable from other
    hosts (``remote``) a request names no file of this machine: its poses come as ``keys``."""
    if isinstance(msg, A.PathPlay) and msg.keys is None and msg.path not in BUILTIN:
        if remote:
            raise ValueError(
                f"this run's API is reachable from other hosts, so it opens no file a request names ({msg.path!r}): "
                f"play {', '.join(BUILTIN)}, or send the head path's poses as 'keys' (the Client and `pcvr api play FILE` do)."
            )
        if os.path.isfile(msg.path):
            return dataclasses.replace(msg, path=os.path.abspath(msg.path))
    return msg


def service_answer(request: ApiRequest, msg):
    """The API reply to ``request`` from its service's reply ``msg``; a reply of the wrong type is
    refused (ValueError), an error reply raises nothing and is returned as it is."""
    if isinstance(msg, codec.Failed):
        return msg
    if isinstance(msg, A.EyeImage):
        from PIL import Image

        img = Image.frombytes("RGBA", (msg.width, msg.height), bytes(msg.rgba))
        buf = io.BytesIO()
        img.save(buf, format="PNG")
        return A.ScreenshotReply(msg.width, msg.height, msg.frame, base64.b64encode(buf.getvalue()).decode())
    if f"{request.env.type}_reply" != msg.TYPE:
        raise ValueError(f"a {msg.TYPE!r} does not answer {request.env.type!r}")
    return msg


# ---- the requests the launcher answers itself --------------------------------------------------


def _status(launcher, request, msg: A.StatusRequest) -> A.StatusReply:
    recent = launcher.frame_log.newest(90)
    pose = launcher.frame_log.last_pose
    return A.StatusReply(
        run_id=launcher.run_id,
        run_dir=str(launcher.run_dir),
        uptime_s=time.monotonic() - launcher.started,
        hmd=launcher.info.hmd,
        datasets=launcher.datasets,
        pool=launcher.pool_spec.to_dict(),
        services=launcher.sup.status(),
        config_seq=launcher.config_seq,
        frames=launcher.frame_log.seen,
        recent=summarize(recent),
        frame=frame_state(launcher),
        head=pose.head if pose else None,
        scene=launcher.info.scene,
    )


def _config_get(launcher, request, msg: A.ConfigGet) -> A.ConfigGetReply:
    if msg.key is None:
        return A.ConfigGetReply(values={k: _clean(v) for k, v in launcher.config.items()}, seq=launcher.config_seq)
    if msg.key not in cfg.BY_NAME:
        raise ValueError(f"unknown config key {msg.key!r}.")
    k = cfg.BY_NAME[msg.key]
    return A.ConfigGetReply(
        key=msg.key,
        value=_clean(launcher.config[msg.key]),
        default=_clean(k.default),
        help=k.help,
        choices=list(k.choices),
        lo=k.lo,
        hi=k.hi,
    )


def _config_set(launcher, request, msg: A.ConfigSet) -> A.ConfigSetReply:
    changed = launcher.set_config(msg.values)
    return A.ConfigSetReply({k: _clean(v) for k, v in changed.items()}, launcher.config_seq)


def _stats(launcher, request, msg: A.StatsRequest) -> A.StatsReply | None:
    log = launcher.frame_log
    if msg.past and not len(log):
        return A.StatsReply(0, frame_state(launcher))  # nothing seen yet: nothing to wait for
    n = min(msg.frames, len(log)) if msg.past else msg.frames
    launcher.waiting_stats.append(
        StatsWait(request, n, log.seen - (n if msg.past else 0), time.monotonic() + 10.0 + msg.frames / 10.0)
    )
    return None


def _send_input(launcher, request, msg: A.InputRequest) -> A.InputReply:
    send(launcher.control, M.InputEvent("api", msg.kind, msg.code, list(msg.value)), sender="launcher")
    return A.InputReply(True)


def _shutdown(launcher, request, msg: A.ShutdownRequest) -> A.ShutdownReply:
    launcher.stopping = True
    return A.ShutdownReply(True)


HANDLERS: dict[type, Callable] = {
    A.StatusRequest: _status,
    A.ConfigGet: _config_get,
    A.ConfigSet: _config_set,
    A.StatsRequest: _stats,
    A.InputRequest: _send_input,
    A.ShutdownRequest: _shutdown,
}


def check_stats(launcher) -> None:
    now = time.monotonic()
    log = launcher.frame_log
    keep = []
    for wait in launcher.waiting_stats:
        got = log.seen - wait.start
        if got >= wait.frames:
            frames = log.newest(wait.frames)
            t, n = frames["t"], len(frames["t"])
            secs = float(t[-1] - t[0]) if n > 1 else None
            summary = summarize(frames, secs * n / (n - 1) if secs else None)
            answer(launcher.api, wait.request, A.StatsReply(**summary, frame=frame_state(launcher)))
        elif now > wait.deadline:
            answer(
                launcher.api,
                wait.request,
                error=f"only {got} of {wait.frames} frames arrived in time (is render running?).",
            )
        else:
            keep.append(wait)
    launcher.waiting_stats = keep


#: the dynamic budget controller's state, as lod reports it in its heartbeat counters
BUDGET_KEYS = (
    "budget",
    "dynamic_budget",
    "target_fps",
    "target_ms",
    "setpoint_ms",
    "budget_trim",
    "budget_late_share",
    "frame_ms",
    "frame_ms_avg",
    "late_frames",
    "budget_cuts",
    "budget_floor",
    "budget_limit",
    "budget_limit_reason",
    "target_reachable",
)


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
    out.update(
        budget=int(cfgv["budget"]),
        dynamic_budget=bool(cfgv["dynamic_budget"]),
        target_fps=float(cfgv["target_fps"]),
        target_ms=1000.0 / float(cfgv["target_fps"]),
        source="config",
        age_s=None,
    )
    return out
