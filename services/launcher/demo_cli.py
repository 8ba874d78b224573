"""`pcvr demo`: the README's main job, end to end on the bundled real samples.

Builds the samples once (cached under ``$PCVR_CACHE`` or ``~/.cache/pcvr``), starts every service
with the simulated HMD (the desktop window where a display and glfw exist), flies a scripted path
over the data, writes both eyes' screenshots and a frame-time summary, measures between two known
points of autzen_trim and photographs the measurement, and stops cleanly (the
launcher removes its shared memory). The launcher runs as a child process, exactly as
``pcvr run`` would, and the demo drives it through the same API a user script would use.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from services.launcher.supervisor import stop_launcher
from services.runtime.errors import UserError

DATA = Path(__file__).resolve().parents[2] / "data"
SAMPLES = ("vol_total.laz", "autzen_trim.laz")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("-o", "--output", default="out/demo", help="directory for screenshots and the summary")
    p.add_argument("--samples", nargs="+", default=list(SAMPLES), help="files under data/ (or paths) to show")
    p.add_argument("--path", default="flyover", help="head path: flyover, orbit, overview or a JSON/CSV file")
    p.add_argument("--seconds", type=float, default=12.0, help="how long to fly before the screenshots")
    p.add_argument(
        "--scale",
        type=float,
        default=0.15,
        help="render size as a fraction of the Vive's 1080x1200 per eye (llvmpipe: keep it small)",
    )
    p.add_argument(
        "--hmd",
        choices=("auto", "simulated", "desktop"),
        default="auto",
        help="auto: the desktop window where a display exists, else the simulated headset",
    )
    p.add_argument("--memory", default="256M", help="shared-memory budget of the point pool")


def _find_run(base: Path, launcher_pid: int, deadline: float):
    from protocol.addresses import find_runs

    while time.monotonic() < deadline:
        for info in find_runs(base):
            if info.launcher_pid == launcher_pid:
                return info
        time.sleep(0.2)
    return None


def run(args: argparse.Namespace) -> int:
    from protocol import codec
    from protocol.addresses import run_base
    from services.launcher.client import ApiError, Client
    from services.launcher.scene import ensure_dataset
    from services.launcher.stats import table
    from services.render.hmd import probe

    hmd = args.hmd
    if hmd == "auto":
        hmd = "desktop" if probe("desktop") is None else "simulated"
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    datasets = []
    for s in args.samples:
        p = Path(s) if Path(s).exists() else DATA / s
        if not p.exists():
            raise UserError(f"sample {s} not found (looked in {DATA}).")
        t0 = time.perf_counter()
        datasets.append(ensure_dataset(str(p)))
        print(f"demo: dataset {p.name} ready ({time.perf_counter() - t0:.1f} s): {datasets[-1]}", flush=True)
    base = run_base()
    cmd = [
        sys.executable,
        "-m",
        "services.launcher.cli",
        "run",
        *datasets,
        "--hmd",
        hmd,
        "--scale",
        str(args.scale),
        "--memory",
        args.memory,
        "--quiet",
        "--run-base",
        str(base),
    ]
    launcher = subprocess.Popen(cmd, start_new_session=True)
    try:
        info = _find_run(base, launcher.pid, time.monotonic() + 60)
        if info is None:
            raise UserError("the launcher did not come up within 60 s (see its log under " + str(base) + ").")
        print(
            f"demo: run {info.run_id} started ({hmd} HMD, scale {args.scale}); log {info.run_dir}/pcvr.log", flush=True
        )
        c = Client(info, timeout=30)
        _wait_frames(c, 5, 60)
        played = c.path_play(args.path, loop=False)
        duration = min(args.seconds, played.duration_s or args.seconds)
        print(f"demo: flying {played.path} for {duration:.0f} s", flush=True)
        t0 = time.monotonic()
        before = c.status().frames
        time.sleep(max(0.0, duration / 2))
        for eye in ("left", "right"):
            c.screenshot(eye, out / f"flight_{eye}.png")
        time.sleep(max(0.0, t0 + duration - 1.0 - time.monotonic()))
        frames = max(5, c.status().frames - before)
        summary = codec.body_of(c.stats(frames=min(frames, 2000), past=True))
        summary["wall_s"] = time.monotonic() - t0
        c.path_play("overview")
        time.sleep(2.0)
        for eye in ("left", "right"):
            c.screenshot(eye, out / f"{eye}.png")
        measured = _measure(c, datasets, out)
        if measured:
            summary["measurement"] = measured
        status = c.status()
        summary["services"] = {n: {"restarts": s["restarts"], "state": s["state"]} for n, s in status.services.items()}
        summary["hmd"], summary["scale"], summary["datasets"] = hmd, args.scale, datasets
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
        text = table(summary)
        (out / "summary.txt").write_text(text + "\n")
        print(text)
        print(
            f"demo: {summary.get('fps') or 0:.1f} fps, {summary['points']['mean']:.0f} points per eye, "
            f"{summary['missed_vsyncs']} missed vsyncs; wrote {out}/left.png, right.png (overview), flight_left.png, flight_right.png, summary.json",
            flush=True,
        )
        c.shutdown()
        launcher.wait(timeout=30)
    except ApiError as exc:
        raise UserError(f"the demo's run did not answer: {exc}") from None
    finally:
        stop_launcher(launcher)
    print(f"demo: stopped cleanly (exit {launcher.returncode})", flush=True)
    return 0 if launcher.returncode == 0 else 1


#: two points of autzen_trim (Oregon State Plane, feet), the README's "Measuring" example
AUTZEN_PICKS = ((637148.02, 849062.46, 422.24), (636268.20, 849260.72, 427.92))


def _measure(c, datasets: list[str], out: Path) -> dict | None:
    """Measure between two known points of autzen_trim, if it is shown, and photograph the
    measurement from above (markers, line, distance label): what a surveyor does first."""
    from protocol.crs import unit_symbol
    from services.launcher.client import ApiError

    cloud = next((i for i, d in enumerate(datasets) if Path(d).name.startswith("autzen_trim")), None)
    if cloud is None:
        return None
    try:
        c.measure_clear()
        a, b = (c.pick(p, cloud=cloud) for p in AUTZEN_PICKS)
        m = c.measure(a, b)
        sa, sb = (np.asarray(p.scene, np.float64) for p in (a, b))
        mid = (sa + sb) / 2
        c.pose([mid[0], mid[1], max(sa[2], sb[2]) + 1.2 * float(np.linalg.norm(sb - sa))], 0.0, -90.0)
        time.sleep(3.0)
        for eye in ("left", "right"):
            c.screenshot(eye, out / f"measure_{eye}.png")
    except ApiError as exc:
        print(f"demo: the measurement step did not answer ({exc}); skipped", flush=True)
        return None
    u = unit_symbol(m.unit) or m.unit
    print(
        f"demo: measured {m.slope:.3f} {u} between two points of autzen_trim (horizontal "
        f"{m.horizontal:.3f} {u}, vertical {m.vertical:.3f} {u}); shown in {out}/measure_left.png",
        flush=True,
    )
    return {k: getattr(m, k) for k in ("slope", "horizontal", "vertical", "unit", "how")}


def _wait_frames(c, n: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if c.status().frames >= n:
            return
        time.sleep(0.3)
    raise UserError("render produced no frames within the time limit (see the run's log).")
