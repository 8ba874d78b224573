"""A run's directory and the traces a run leaves on the machine: made at start, removed at the end.

Why in one place: a launcher can be killed -9, so whatever one run leaves (its /dev/shm segments,
its run file, its ipc socket files) must be recognisable and removable by the *next* launcher, and
what a start-up failure has made so far must be undone before the one-sentence error. The rules
for both (segment names carry the launcher's pid; sockets live in the run directory or in a
directory of the same name beside it) are kept together here.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path

import zmq

from protocol import shm
from protocol.addresses import CONFIG_FILE, LOG_FILE, RUN_FILE, SHM_PREFIX, find_runs, make_addresses, pid_alive
from services.runtime.errors import UserError

log = logging.getLogger("launcher")


PID_MAX = 1 << 22  # Linux's largest pid: longer numbers in a segment name are not pids


def clean_stale_segments() -> list[str]:
    """Segments named ``pcvr_<launcher pid>_...`` whose launcher is gone (any run base)."""
    gone = []
    for name in shm.segments(SHM_PREFIX):
        head = name[len(SHM_PREFIX) :].split("_", 1)[0]
        if head.isdigit() and 0 < int(head) < PID_MAX and not pid_alive(int(head)):
            if shm.unlink(name):
                gone.append(name)
    if gone:
        log.info("removed %d shared-memory segment(s) of dead runs: %s", len(gone), ", ".join(gone))
    return gone


def clean_stale_runs(base: Path) -> None:
    clean_stale_segments()
    for info in find_runs(base, live_only=False):
        try:
            os.kill(info.launcher_pid, 0)
            continue
        except ProcessLookupError:
            pass
        except PermissionError:
            continue
        gone = shm.unlink_prefix(info.shm_prefix) if info.shm_prefix else []
        if gone:
            log.info("removed %d segment(s) left by dead run %s", len(gone), info.run_id)
        Path(info.run_dir, RUN_FILE).unlink(missing_ok=True)


def run_addresses(run_dir: Path, transport: str, api_endpoint: str | None) -> dict[str, str]:
    """Every endpoint of the run, or one sentence saying which option to change."""
    try:
        addresses = make_addresses(run_dir, transport, api=api_endpoint)
    except (ValueError, OSError) as exc:
        raise UserError(
            f"cannot make {transport} sockets for the run directory {run_dir} "
            f"({str(exc).rstrip('.')}); use a shorter --run-base or --transport tcp."
        ) from None
    limit = getattr(zmq, "IPC_PATH_MAX_LEN", 107) or 107
    for name, addr in addresses.items():
        if addr.startswith("ipc://") and len(addr[6:].encode()) > limit:
            hint = (
                "a shorter --api path or tcp://127.0.0.1:PORT"
                if name == "api" and api_endpoint
                else "a shorter --run-base or --transport tcp"
            )
            raise UserError(
                f"the ipc path {addr[6:]} is {len(addr[6:].encode())} bytes, longer than a unix "
                f"socket allows ({limit}); use {hint}."
            )
        if "://" not in addr:
            raise UserError(
                f"--api {addr!r} is not a ZeroMQ endpoint (e.g. tcp://127.0.0.1:5555 or ipc:///tmp/pcvr-api.sock)."
            )
    return addresses


def setup_logging(run_dir: Path, console: bool) -> None:
    """Every logger of the launcher process into the run's log file (and the console)."""
    fmt = logging.Formatter("%(asctime)s.%(msecs)03d %(name)-11s %(message)s", "%H:%M:%S")
    fh = logging.FileHandler(run_dir / LOG_FILE)
    fh.setFormatter(fmt)
    root = logging.getLogger()
    root.handlers[:] = [fh]
    if console:
        ch = logging.StreamHandler()
        ch.setFormatter(fmt)
        root.addHandler(ch)
    root.setLevel(logging.INFO)


def close_logging() -> None:
    """Close the run's log file (before its directory is removed)."""
    for h in logging.getLogger().handlers:
        h.close()
    logging.getLogger().handlers[:] = []


def remove_socket_files(addresses: dict[str, str]) -> None:
    for addr in addresses.values():
        if addr.startswith("ipc://"):
            Path(addr[6:]).unlink(missing_ok=True)


def remove_socket_dir(addresses: dict[str, str], run_dir: Path) -> None:
    """The directory of the run's ipc sockets, where it is not the run directory itself."""
    sock_dir = Path(next(iter(addresses.values()))[6:]).parent
    if sock_dir != run_dir and sock_dir.name == run_dir.name:
        shutil.rmtree(sock_dir, ignore_errors=True)


def write_config_file(run_dir: Path, config: dict) -> None:
    """The run's config as JSON (NaN as null), replaced in one step: readers never see half a file."""
    p = run_dir / CONFIG_FILE
    tmp = p.with_suffix(".tmp")
    tmp.write_text(json.dumps({k: (None if isinstance(v, float) and v != v else v) for k, v in config.items()}))
    os.replace(tmp, p)


def remove_run_dir(run_dir: str) -> None:
    shutil.rmtree(run_dir, ignore_errors=True)
