"""`pcvr bench desktop`: frame times of the desktop view (``--hmd desktop``) in a real window.

Starts Xvfb (:mod:`bench.xdisplay`), runs ``pcvr run DATASET... --hmd desktop --window WxH`` for
each ``--window`` (1280x800, and a quarter of its pixels as the baseline measured in the same
run), fits everything in view (the ``z`` key, sent through the API) and measures render's frame
times from its ``frame_stats`` in four phases: every point drawn (dynamic budget off, the budget
above the data's size) with the heads-up display on, the same with it off, the same with
eye-dome lighting off (the default's one post pass), a fixed lower ``--budget``, and the dynamic
budget holding ``--target-fps``. The window is Mesa's llvmpipe
through GLX, as on a desktop without a GPU. With ``--screenshots DIR`` it also writes the
README's pictures of the first window, read back from the X server: the view orbited by a drag
(``desktop_view.png``) and a measurement made by two double clicks in the top view
(``desktop_measure.png``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bench.xdisplay import XDisplay, start_xvfb, stop_xvfb
from services.launcher.supervisor import stop_launcher

ROOT = Path(__file__).resolve().parents[1]


def window_size(text: str) -> tuple[int, int]:
    w, h = (int(v) for v in text.lower().split("x"))
    return w, h


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("datasets", nargs="*", help="datasets or point files (default: data/autzen_trim.laz)")
    p.add_argument(
        "--window", type=window_size, action="append", default=None, help="window sizes (default: 1280x800 640x400)"
    )
    p.add_argument("--frames", type=int, default=20, help="frames summarised per phase")
    p.add_argument("--budget", type=int, default=50_000, help="the fixed lower budget of the third phase")
    p.add_argument("--target-fps", type=float, default=15.0, help="what the dynamic budget holds in the last phase")
    p.add_argument("--screenshots", default=None, metavar="DIR", help="write the README's window pictures here")
    p.add_argument("--out", default=None, help="write the figures as JSON here")


def _wait_loaded(c, seconds: float = 90.0) -> None:
    """Until no node was uploaded for 2 s."""
    deadline = time.monotonic() + seconds
    quiet = time.monotonic()
    while time.monotonic() < deadline and time.monotonic() - quiet < 2.0:
        st = c.stats(frames=5)
        if st.uploads:
            quiet = time.monotonic()


def _phase(c, name: str, frames: int) -> dict:
    """The next ``frames`` frames, summarised once they are drawn (a slow window takes its time)."""
    start = c.status().frames
    deadline = time.monotonic() + 600
    while c.status().frames < start + frames and time.monotonic() < deadline:
        time.sleep(0.5)
    st = c.stats(frames=frames, past=True)
    return {
        "phase": name,
        "fps": st.fps,
        "wall_ms": st.wall_ms,
        "cpu_ms": st.cpu_ms,
        "draw_ms": st.draw_ms,
        "submit_ms": st.submit_ms,
        "points": st.points.get("mean"),
        "budget": st.budget.get("last"),
    }


def _screenshots(c, xd: XDisplay, out: Path) -> None:
    from PIL import Image

    out.mkdir(parents=True, exist_ok=True)
    win = xd.window("pcvr")
    x0, y0, w, h = win["x"], win["y"], win["width"], win["height"]

    def settle(s: float = 1.5) -> None:
        time.sleep(s)
        _wait_loaded(c, 30)

    xd.move(x0 + w // 2, y0 + h // 2)
    time.sleep(0.2)
    xd.button(1, True)  # orbit: a quarter turn and a little higher
    for k in range(1, 11):
        xd.move(x0 + w // 2 - 18 * k, y0 + h // 2 + 6 * k)
        time.sleep(0.1)
    xd.button(1, False)
    xd.click(4)  # one wheel step closer, towards the middle
    settle()
    Image.fromarray(xd.grab(win["id"], w, h)).save(out / "desktop_view.png", optimize=True)
    c.send_input("key", "u", [1.0])  # the top view
    settle()
    img = xd.grab(win["id"], w, h)
    bg = img[0, w - 1]
    data = np.argwhere(np.any(img != bg, axis=2))
    pts = []
    for fx, fy in ((0.35, 0.4), (0.68, 0.62)):  # two data pixels near these places
        d = np.hypot(data[:, 1] - fx * w, data[:, 0] - fy * h)
        py, px = data[int(np.argmin(d))]
        pts.append((int(px), int(py)))
    c.measure_clear()
    for px, py in pts:
        xd.move(x0 + px, y0 + py)
        time.sleep(0.2)
        xd.click(1)
        xd.click(1)
        time.sleep(0.8)
    settle(2.0)
    Image.fromarray(xd.grab(win["id"], w, h)).save(out / "desktop_measure.png", optimize=True)
    ml = c.measurements()
    if ml.measurements:
        m = ml.measurements[0]
        print(f"screenshots in {out}: a measurement of {m['slope']:.3f} {m['unit']} between {pts[0]} and {pts[1]}")
    c.send_input("key", "z", [1.0])
    settle()


def run_window(datasets, size, args, display: str, screenshots: Path | None) -> list[dict]:
    from protocol.addresses import find_runs
    from services.launcher.client import Client

    base = Path(os.environ.get("PCVR_RUN_BASE") or f"/tmp/pcvr-bench-{os.getuid()}")
    env = dict(os.environ, DISPLAY=display)
    env.pop("WAYLAND_DISPLAY", None)
    cmd = [sys.executable, "-m", "services.launcher.cli", "run", *datasets, "--hmd", "desktop"]
    cmd += ["--window", f"{size[0]}x{size[1]}", "--quiet", "--run-base", str(base)]
    cmd += ["--set", "dynamic_budget=off", "--set", "budget=20000000"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, start_new_session=True)
    xd = XDisplay(display)
    rows = []
    try:
        info, deadline = None, time.monotonic() + 120
        while info is None and time.monotonic() < deadline:
            info = next((r for r in find_runs(base) if r.launcher_pid == proc.pid and "render" in r.pids), None)
            time.sleep(0.2)
        if info is None:
            raise RuntimeError("the run did not start")
        c = Client(info, timeout=120)
        while c.status().frames < 5:
            time.sleep(0.2)
        c.send_input("key", "z", [1.0])  # everything in view
        _wait_loaded(c)
        if screenshots is not None:
            _screenshots(c, xd, screenshots)
        label = f"{size[0]}x{size[1]}"
        rows.append(dict(_phase(c, "all points, hud on", args.frames), window=label))
        c.config_set("hud", False)
        rows.append(dict(_phase(c, "all points, hud off", args.frames), window=label))
        c.config_set("hud", True)
        c.config_set("edl", False)
        rows.append(dict(_phase(c, "all points, edl off", args.frames), window=label))
        c.config_set("edl", True)
        c.config_set("budget", args.budget)
        time.sleep(1.0)
        rows.append(dict(_phase(c, f"budget {args.budget:,}", args.frames), window=label))
        c.config_set({"target_fps": args.target_fps, "dynamic_budget": True})
        time.sleep(10.0)  # the controller settles
        rows.append(dict(_phase(c, f"dynamic, {args.target_fps:g} fps", args.frames), window=label))
    finally:
        xd.close()
        stop_launcher(proc)
    return rows


def main(args: argparse.Namespace) -> int:
    from services.launcher.scene import ensure_dataset

    datasets = [ensure_dataset(d) for d in (args.datasets or [str(ROOT / "data" / "autzen_trim.laz")])]
    sizes = args.window or [(1280, 800), (640, 400)]
    big = max(sizes, key=lambda s: s[0] * s[1])
    proc, display = start_xvfb(f"{max(1600, big[0] + 64)}x{max(1000, big[1] + 64)}x24")
    rows: list[dict] = []
    try:
        for k, size in enumerate(sizes):
            shots = Path(args.screenshots) if args.screenshots and k == 0 else None
            rows += run_window(datasets, size, args, display, shots)
    finally:
        stop_xvfb(proc)
    print(
        f"\n{'window':>9}  {'phase':<22} {'fps':>5} {'wall p50':>8} {'p95':>7} {'cpu p50':>8} {'draw p50':>8} "
        f"{'submit':>7} {'points':>9} {'budget':>9}"
    )
    for r in rows:
        print(
            f"{r['window']:>9}  {r['phase']:<22} {r['fps'] or 0:5.1f} {r['wall_ms'].get('p50', 0):8.1f} "
            f"{r['wall_ms'].get('p95', 0):7.1f} {r['cpu_ms'].get('p50', 0):8.1f} {r['draw_ms'].get('p50', 0):8.1f} "
            f"{r['submit_ms'].get('p50', 0):7.1f} {r['points'] or 0:9.0f} {r['budget'] or 0:9.0f}"
        )
    by = {(r["window"], r["phase"]): r for r in rows}
    labels = [f"{w}x{h}" for w, h in sizes]
    print()
    for label in labels:
        on, off = by.get((label, "all points, hud on")), by.get((label, "all points, hud off"))
        if on and off:
            print(
                f"headline {label}: {on['wall_ms']['p50']:.1f} ms per frame (p50, all {on['points']:.0f} points, "
                f"hud on), {off['wall_ms']['p50']:.1f} ms with the hud off"
            )
    if len(labels) > 1:
        a, b = by.get((labels[0], "all points, hud on")), by.get((labels[1], "all points, hud on"))
        if a and b:
            print(f"headline: {labels[0]} costs {a['wall_ms']['p50'] / b['wall_ms']['p50']:.2f}x {labels[1]} per frame")
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=1))
    return 0
