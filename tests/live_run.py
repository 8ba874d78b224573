"""Whole-run test support: a real `pcvr run` (launcher and every service as processes) in a run
base of its own, waited for until it draws, and stopped with the checks every such test makes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from protocol import shm
from protocol.addresses import find_runs
from services.launcher.client import ApiError, Client

ROOT = Path(__file__).resolve().parents[1]
AUTZEN = ROOT / "data" / "autzen_trim.laz"


def until(pred, timeout: float, what: str, step: float = 0.2, diagnose=None):
    """``pred()`` once it is truthy (API errors count as not yet), or AssertionError naming ``what``
    (with ``diagnose()``'s text appended: what the run was doing)."""
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        try:
            last = pred()
            if last:
                return last
        except ApiError:
            pass
        time.sleep(step)
    extra = ""
    if diagnose is not None:
        try:
            extra = "\n" + diagnose()
        except Exception as exc:  # the diagnosis must not hide the timeout
            extra = f"\n(no diagnosis: {exc!r})"
    raise AssertionError(f"timed out waiting for {what} (last: {last!r}){extra}")


def diagnosis(client: Client, info, log_lines: int = 60) -> str:
    """Each service's state and restarts, and the tail of the run's log: a failed wait in CI says
    what the run was doing."""
    lines = []
    try:
        st = client.status()
        for name, s in st.services.items():
            lines.append(
                f"{name}: alive={s.get('alive')} pid={s.get('pid')} restarts={s.get('restarts')} "
                f"state={s.get('state')!r}"
            )
    except ApiError as exc:
        lines.append(f"status: {exc}")
    log = Path(info.run_dir) / "pcvr.log"
    if log.exists():
        lines += ["--- pcvr.log (tail) ---", *log.read_text(errors="replace").splitlines()[-log_lines:]]
    return "\n".join(lines)


def wait_drawn(client: Client, info, min_mean: float = 1000, timeout: float = 60):
    """Until the last frames drew more than ``min_mean`` points on average."""
    return until(
        lambda: client.stats(frames=3).points["mean"] > min_mean,
        timeout,
        "points drawn",
        diagnose=lambda: diagnosis(client, info),
    )


def png_rgb(data: bytes):
    """A PNG screenshot as an (h, w, 3) int16 array (signed, so differences do not wrap)."""
    import io

    import numpy as np
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB")).astype(np.int16)


def build_autzen(tmp_path_factory, folder: str = "data") -> str:
    from services.loader.build import build_dataset

    out = tmp_path_factory.mktemp(folder) / "autzen.pcvr"
    build_dataset([str(AUTZEN)], str(out), leaf_size=10000)
    return str(out)


def start_run(
    dataset: str,
    base: Path,
    *extra: str,
    hang_timeout: float | None = 4.0,
    first_frames_s: float = 60,
    env_extra: dict | None = None,
):
    """(process, run info, client, env) of a run at scale 0.15 with a fixed budget, drawing."""
    env = dict(os.environ, PCVR_RUN_BASE=str(base), **(env_extra or {}))
    cmd = [
        sys.executable,
        "-m",
        "services.launcher.cli",
        "run",
        dataset,
        "--scale",
        "0.15",
        "--quiet",
        "--memory",
        "64M",
        "--set",
        "dynamic_budget=off",
        *extra,
    ]
    if hang_timeout is not None:
        cmd += ["--hang-timeout", str(hang_timeout)]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, start_new_session=True)

    def started():
        if proc.poll() is not None:
            raise AssertionError(f"pcvr run exited with status {proc.returncode} before writing its run file")
        return next((r for r in find_runs(base) if r.launcher_pid == proc.pid), None)

    info = until(started, 60, "the run file")
    client = Client(info, timeout=30)
    until(lambda: client.status().frames > 3, first_frames_s, "first frames", diagnose=lambda: diagnosis(client, info))
    return proc, info, client, env


def stop_run(proc, info, sig=signal.SIGINT, check: bool = True) -> int:
    """Stop a run as a user would (Ctrl-C by default); with ``check``: exit 0, no segment left."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        code = proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        raise
    if check:
        assert code == 0, (Path(info.run_dir) / "pcvr.log").read_text()[-3000:]
        assert shm.segments(info.shm_prefix) == [], "shared memory left behind"
    return code
