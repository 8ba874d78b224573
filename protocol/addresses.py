"""Where every socket of one run lives, and the run file that lets tools attach to it.

Why a per-run directory: ``ipc://`` endpoints are files, and one directory per run keeps two runs
(or a test next to a demo) from stealing each other's sockets; it also holds the run file
(``run.json``), the current config (``config.json``) and the log (``pcvr.log``). The directory lives
under ``$PCVR_RUN_BASE`` or ``$XDG_RUNTIME_DIR/pcvr`` or ``/tmp/pcvr-<uid>``; tools find the newest
live run there without options.

Why ``tcp://127.0.0.1`` only by option: loopback TCP works where ipc paths do not (other OSes,
containers sharing a network namespace), and binding only to 127.0.0.1 keeps the API private
unless the user names another host.
"""

from __future__ import annotations

import json
import os
import secrets
import socket
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from protocol.envelope import PROTOCOL_VERSION

RUN_FILE = "run.json"
CONFIG_FILE = "config.json"
LOG_FILE = "pcvr.log"

#: socket name -> (pattern of the binding side, the service that binds it)
SOCKETS: dict[str, tuple[str, str]] = {
    "api": ("ROUTER", "launcher"),  # public JSON API; scripts connect DEALER/REQ
    "control": ("PUB", "launcher"),  # config, stop, forwarded API requests, input -> every service (SUB)
    "launcher_in": ("PULL", "launcher"),  # heartbeat, replies to forwarded requests <- every service (PUSH)
    "render_pub": ("PUB", "render"),  # pose, frame_stats, resident, input, nodes_unreadable -> lod, interaction...
    "render_in": ("PULL", "render"),  # node_ready, loader_hello, nodes_unreadable <- loader (PUSH)
    "lod_pub": ("PUB", "lod"),  # draw_list -> render (SUB)
    "loader_in": ("PULL", "loader"),  # load_request <- lod, slot_release/render_hello <- render
    "interaction_pub": ("PUB", "interaction"),  # rig_move, cloud_model, config_change, overlay... (SUB)
}

SERVICES = ("loader", "lod", "render", "interaction")
SHM_PREFIX = "pcvr_"


def run_base() -> Path:
    env = os.environ.get("PCVR_RUN_BASE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    if xdg and os.path.isdir(xdg) and os.access(xdg, os.W_OK):
        return Path(xdg) / "pcvr"
    return Path(f"/tmp/pcvr-{os.getuid()}")


def new_run_id() -> str:
    return f"{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(3)}"


def _free_tcp_port(host: str) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def make_addresses(
    run_dir: Path, transport: str = "ipc", host: str = "127.0.0.1", api: str | None = None
) -> dict[str, str]:
    """Endpoints for every socket of :data:`SOCKETS`. ``api`` overrides the API endpoint."""
    if transport not in ("ipc", "tcp"):
        raise ValueError(f"transport must be ipc or tcp, not {transport!r}")
    out = {}
    sock_dir = Path(run_dir)
    longest = max(len(n) for n in SOCKETS) + len(".sock") + 1
    if transport == "ipc" and len(str(sock_dir)) + longest > 100:
        # unix socket paths are limited to ~107 bytes: fall back to a short directory under /tmp
        sock_dir = Path(f"/tmp/pcvr-{os.getuid()}-s") / Path(run_dir).name
        sock_dir.parent.mkdir(mode=0o700, exist_ok=True)
        sock_dir.mkdir(mode=0o700, exist_ok=True)
    for name in SOCKETS:
        if transport == "ipc":
            path = sock_dir / f"{name}.sock"
            if len(str(path)) > 100:
                raise ValueError(f"ipc path {path} is too long for a unix socket; use --transport tcp.")
            out[name] = f"ipc://{path}"
        else:
            out[name] = f"tcp://{host}:{_free_tcp_port(host)}"
    if api:
        out["api"] = api
    return out


@dataclass
class RunInfo:
    """The run file: everything a service or a tool needs to attach to a run."""

    run_id: str
    run_dir: str
    addresses: dict[str, str]
    datasets: list[str]
    shm_prefix: str
    pool: dict = field(default_factory=dict)  # shm.PoolSpec as a dict
    pids: dict[str, int] = field(default_factory=dict)
    launcher_pid: int = 0
    hmd: str = "simulated"
    options: dict = field(default_factory=dict)  # render scale, head path, memory budget...
    scene: dict = field(default_factory=dict)  # per-cloud model matrices, scene bbox
    started: float = 0.0  # time.time()
    key_file: str = ""  # the API key (protocol.auth), where the API requires signed requests
    protocol: str = PROTOCOL_VERSION

    def write(self) -> Path:
        path = Path(self.run_dir) / RUN_FILE
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(asdict(self), indent=2))
        os.replace(tmp, path)
        return path

    @classmethod
    def read(cls, path: str | os.PathLike) -> RunInfo:
        p = Path(path)
        if p.is_dir():
            p = p / RUN_FILE
        raw = json.loads(p.read_text())
        known = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in raw.items() if k in known})


def pid_alive(pid: int) -> bool:
    """Whether a process with this pid exists (one owned by another user counts)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def find_runs(base: Path | None = None, live_only: bool = True) -> list[RunInfo]:
    """Runs under ``base``, newest first (a run whose launcher died is skipped when live_only)."""
    base = base or run_base()
    runs = []
    if not base.is_dir():
        return runs
    for p in base.glob(f"*/{RUN_FILE}"):
        try:
            info = RunInfo.read(p)
        except (OSError, ValueError, TypeError):
            continue
        if live_only and not pid_alive(info.launcher_pid):
            continue
        runs.append(info)
    runs.sort(key=lambda r: r.started, reverse=True)
    return runs


def newest_run(base: Path | None = None) -> RunInfo | None:
    runs = find_runs(base)
    return runs[0] if runs else None
