"""The control panel's model: plain Python, no Qt, so it is testable against a real run.

:class:`PanelModel` owns one :class:`~services.launcher.client.Client` and the state the panel
shows: the run's status (services, pids, restarts), the config values, a rolling history of frame
samples (cpu/gpu/wall ms, fps, points, nodes, the dynamic budget) and the last error sentence.
Every method talks to the socket API synchronously and raises :class:`ApiError` with the server's
one-sentence reason; the Qt view calls them from one worker thread, never from the GUI thread.
The status and config replies are read here only (a :class:`Snapshot` carries what the boxes
show, its :class:`RunHeader` the run's lines); the stats reply is read by :mod:`services.ui.fmt`.

The config form is described by :func:`form_groups`, generated from ``protocol.config.KEYS``:
a key joins the group of its root name (``edl.strength`` -> ``edl`` -> post-processing); a key
whose root is not known joins the group of the key before it in ``KEYS``, which is ordered by
section, so a new key shows up in the right place without a change here.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocol import api as A
from protocol import config as cfg
from protocol.addresses import RUN_FILE
from services.launcher.client import ApiError, Client

__all__ = [
    "GROUP_TITLES",
    "HEAD_PATHS",
    "FrameSample",
    "PanelModel",
    "RunHeader",
    "Snapshot",
    "Widget",
    "form_groups",
    "format_value",
    "parent_of",
    "widget_kind",
]

GROUP_TITLES = ("Performance techniques", "Point appearance", "Post-processing", "Colour", "Budget", "Other")
ROOTS = {
    "hidden_mesh": 0,
    "reverse_painter": 0,
    "single_pass_stereo": 0,
    "stereo_border_shrink": 0,
    "point_size": 1,
    "point_size_px": 1,
    "point_size_min_px": 1,
    "point_size_max_px": 1,
    "round_points": 1,
    "paraboloids": 1,
    "edl": 2,
    "ssao": 2,
    "fill": 2,
    "blur": 2,
    "msaa": 2,
    "color_scheme": 3,
    "elevation": 3,
    "budget": 4,
    "dynamic_budget": 4,
    "target_fps": 4,
    "min_node_px": 4,
    "upload_budget": 4,
    "gpu_memory_points": 4,
}
HEAD_PATHS = ("orbit", "flyover", "overview")


class Widget:
    """What kind of editor a key gets."""

    CHECK, COMBO, SPIN_INT, SPIN_FLOAT, TEXT = "check", "combo", "spin_int", "spin_float", "text"


def widget_kind(key: cfg.Key) -> str:
    if key.kind is bool:
        return Widget.CHECK
    if key.choices:
        return Widget.COMBO
    if key.kind in (int, float) and key.lo is not None and key.hi is not None:
        return Widget.SPIN_INT if key.kind is int else Widget.SPIN_FLOAT
    return Widget.TEXT  # open-ended numbers (elevation.*: NaN = automatic) and text


def parent_of(key: cfg.Key, by_name: dict[str, cfg.Key] = cfg.BY_NAME) -> str | None:
    """``edl.strength`` -> ``edl`` when ``edl`` is a bool key (the panel greys children of an off switch)."""
    root = key.name.split(".", 1)[0]
    if root != key.name and root in by_name and by_name[root].kind is bool:
        return root
    return None


def form_groups(keys: tuple[cfg.Key, ...] = cfg.KEYS) -> list[tuple[str, list[cfg.Key]]]:
    """``[(title, [Key...]), ...]`` in GROUP_TITLES order, empty groups left out."""
    groups: dict[int, list[cfg.Key]] = {}
    prev = len(GROUP_TITLES) - 1  # "Other", for an unknown first key
    for key in keys:
        g = ROOTS.get(key.name, ROOTS.get(key.name.split(".", 1)[0]))
        g = prev if g is None else g
        groups.setdefault(g, []).append(key)
        prev = g
    return [(GROUP_TITLES[g], groups[g]) for g in sorted(groups)]


def format_value(key: cfg.Key, value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if key.kind is bool:
        return "on" if value else "off"
    return str(value)


@dataclass
class FrameSample:
    t: float  # launcher uptime, s
    frames: int  # frames seen by the launcher so far
    fps: float | None  # frames per second since the previous sample
    cpu_ms: float | None  # means over the launcher's last 90 frames
    gpu_ms: float | None
    wall_ms: float | None
    cpu_p99_ms: float | None
    points: float | None
    nodes: float | None
    budget: int | None  # lod's current budget (the dynamic controller's, when on)
    missed: int = 0


@dataclass(frozen=True)
class RunHeader:
    """What the connection box says about the run, read from its status reply."""

    run_id: str
    hmd: str
    uptime_s: float
    frames: int
    datasets: tuple[str, ...]

    @classmethod
    def of(cls, status: A.StatusReply) -> RunHeader:
        return cls(
            str(status.run_id),
            str(status.hmd),
            float(status.uptime_s),
            int(status.frames),
            tuple(status.datasets or ()),
        )


@dataclass
class Snapshot:
    status: A.StatusReply
    services: list[dict]
    samples: list[FrameSample]
    values: dict[str, Any]
    config_seq: int

    @property
    def run(self) -> RunHeader:
        return RunHeader.of(self.status)

    @property
    def target_fps(self) -> float:
        return float(self.values.get("target_fps") or 90.0)


def _mean(summary: dict, key: str) -> float | None:
    d = summary.get(key) or {}
    return d.get("mean") if d.get("n", 1) else None


@dataclass
class PanelModel:
    client: Client
    values: dict[str, Any] = field(default_factory=dict)
    status: A.StatusReply | None = None
    config_seq: int = -1
    history: deque = field(default_factory=lambda: deque(maxlen=240))
    last_error: str | None = None

    target: tuple[str | None, str | None] = (None, None)  # (run, endpoint) as attached

    @property
    def key_file(self) -> str | None:
        """The API key file the client signs with (given, or named by the run file)."""
        return self.client.key_file

    @classmethod
    def attach(
        cls, run: str | None = None, endpoint: str | None = None, timeout: float = 5.0, key_file: str | None = None
    ) -> PanelModel:
        """The newest live run by default; raises ApiError with one sentence when there is none."""
        return cls(Client(run, endpoint=endpoint, timeout=timeout, key_file=key_file), target=(run, endpoint))

    def reattach(self) -> A.StatusReply:
        """Connect again: the same endpoint when one was given, else the newest live run (a new
        ``pcvr run`` after the old one stopped). Returns the new run's status."""
        run, endpoint = self.target
        fresh = Client(
            None if endpoint else (run if run and not self._gone(run) else None),
            endpoint=endpoint,
            timeout=self.client.timeout,
            key_file=self.key_file if endpoint else None,
        )
        self.client.close()
        self.client, self.status, self.config_seq, self.last_error = fresh, None, -1, None
        self.history.clear()
        return self.refresh_status()

    @staticmethod
    def _gone(run: str) -> bool:
        p = Path(run)
        return not (p / RUN_FILE if p.is_dir() else p).exists()

    # ---- reading ----------------------------------------------------------------------------
    @property
    def run_id(self) -> str:
        if self.status:
            return str(self.status.run_id)
        return self.client.info.run_id if self.client.info else "?"

    @property
    def endpoint(self) -> str:
        return self.client.endpoint

    def refresh_status(self) -> A.StatusReply:
        """One status request: services, a new frame sample, and the config when it changed elsewhere."""
        try:
            st = self.client.status()
        except ApiError as exc:
            self.last_error = str(exc)
            raise
        prev = self.history[-1] if self.history else None
        self.status = st
        recent = st.recent or {}
        t, frames = float(st.uptime_s), int(st.frames)
        fps = recent.get("fps")
        if prev is not None and t > prev.t:
            fps = (frames - prev.frames) / (t - prev.t)
        lod = (st.services or {}).get("lod") or {}
        budget = (lod.get("counters") or {}).get("budget")
        p99 = (recent.get("cpu_ms") or {}).get("p99")
        self.history.append(
            FrameSample(
                t,
                frames,
                fps,
                _mean(recent, "cpu_ms"),
                _mean(recent, "gpu_ms"),
                _mean(recent, "wall_ms"),
                p99,
                _mean(recent, "points"),
                _mean(recent, "nodes"),
                int(budget) if budget is not None else None,
                int(recent.get("missed_vsyncs", 0)),
            )
        )
        if int(st.config_seq) != self.config_seq:
            self.refresh_config()
        return st

    def refresh_config(self) -> dict[str, Any]:
        reply = self.client.config_get()
        self.values = dict(reply.values)
        self.config_seq = self.config_seq if reply.seq is None else int(reply.seq)
        return self.values

    def services(self) -> list[dict]:
        """Rows for the services table: name, state, alive, pid, niceness, restarts, heartbeat age."""
        rows = []
        for name, s in sorted(((self.status.services if self.status else None) or {}).items()):
            rows.append(
                {
                    "name": name,
                    "alive": bool(s.get("alive")),
                    "pid": s.get("pid"),
                    "niceness": s.get("niceness"),
                    "state": s.get("fatal") or s.get("state") or "",
                    "restarts": int(s.get("restarts", 0)),
                    "heartbeat_age_s": s.get("heartbeat_age_s"),
                }
            )
        return rows

    @property
    def latest(self) -> FrameSample | None:
        return self.history[-1] if self.history else None

    def poll(self) -> Snapshot:
        """refresh_status, returned as a copy the GUI thread can read while the next poll runs."""
        st = self.refresh_status()
        return Snapshot(st, self.services(), list(self.history), dict(self.values), self.config_seq)

    # ---- changing ---------------------------------------------------------------------------
    def set_value(self, name: str, value: Any) -> Any:
        """Send one ``config set``; returns the value the run now holds (raises with the server's sentence)."""
        try:
            reply = self.client.config_set(name, value)
        except ApiError as exc:
            self.last_error = str(exc)
            raise
        self.last_error = None
        self.values.update(reply.changed)
        self.config_seq = int(reply.seq)
        return self.values.get(name)

    def reset_defaults(self) -> dict[str, Any]:
        """Every key back to its default in one ``config set`` (NaN defaults sent as "nan")."""
        changes = {
            k.name: ("nan" if isinstance(k.default, float) and math.isnan(k.default) else k.default) for k in cfg.KEYS
        }
        self.config_seq = int(self.client.config_set(changes).seq)
        return self.refresh_config()

    def measure(self, frames: int = 300) -> A.StatsReply:
        """Frame stats over the next ``frames`` frames (mean/p50/p95/p99/max), on a socket of its
        own so it can run beside the polling (it takes frames / fps seconds)."""
        with Client(endpoint=self.client.endpoint, timeout=self.client.timeout, key_file=self.key_file) as c:
            return c.stats(frames=frames)

    def play_path(self, path: str = "orbit", speed: float = 1.0, loop: bool = True) -> A.PathPlayReply:
        return self.client.path_play(path, speed=speed, loop=loop)

    def screenshot(self, eye: str, directory: str | Path | None = None) -> tuple[bytes, Path | None]:
        """One eye as PNG bytes, saved as ``<run id>-<eye>-<n>.png`` under ``directory`` when given."""
        png = self.client.screenshot(eye)
        path = None
        if directory is not None:
            d = Path(directory)
            d.mkdir(parents=True, exist_ok=True)
            n = 1
            while (d / f"{self.run_id}-{eye}-{n:03d}.png").exists():
                n += 1
            path = d / f"{self.run_id}-{eye}-{n:03d}.png"
            path.write_bytes(png)
        return png, path

    def shutdown(self) -> A.ShutdownReply:
        return self.client.shutdown()

    def close(self) -> None:
        self.client.close()
