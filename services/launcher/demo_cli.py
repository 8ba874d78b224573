"""`pcvr demo`: the README's main job, end to end on the bundled real samples.

Builds the samples once (cached under ``$PCVR_CACHE`` or ``~/.cache/pcvr``), starts every service
with the simulated HMD (the desktop window where a display and glfw exist), flies a scripted path
over the data, writes both eyes' screenshots and a frame-time summary, measures between two known
points of autzen_trim and photographs the measurement, and stops cleanly (the
launcher removes its shared memory). The launcher runs as a child process, exactly as
``pcvr run`` would, and the demo drives it through the same API a user script would use.

The frame rate it sets, it holds. On a software rasterizer (render's GL renderer is llvmpipe or
softpipe) 90 Hz is out of reach at any budget, so the demo says so and picks a target the machine
can reach: it asks the dynamic budget for more than any machine gives (240 fps) until lod reports
the budget at its floor (``status.frame``: the roots in view), reads the frame time there, and
sets the slowest vsync divisor of 90 Hz (45, 30, 22.5, ... fps) whose period is at least 1.5 times
it, so the budget has room above its floor. The summary reports the fraction of frames on time
(``wall_ms`` within the target's period) and ``frame_times.png`` plots every frame of the flight.
"""

from __future__ import annotations

import argparse
import json
import struct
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
    p.add_argument(
        "--still-scale",
        type=float,
        default=1.0,
        help="size of the overview and measurement stills (1.0: the headset's full 1080x1200 per eye), "
        "rendered offline in a run of their own after the flight",
    )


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
    launcher, info = _start(datasets, hmd, args.scale, args.memory, base, ())
    try:
        c = Client(info, timeout=30)
        _wait_frames(c, 5, 60)
        target = _reachable_target(c)
        recorder = FrameRecorder(info)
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
        flight = recorder.stop()
        summary["target"] = target | on_time(flight, target["target_ms"])
        plot = frame_time_plot(flight, target, out / "frame_times.png")
        status = c.status()
        summary["services"] = {n: {"restarts": s["restarts"], "state": s["state"]} for n, s in status.services.items()}
        summary["hmd"], summary["scale"], summary["datasets"] = hmd, args.scale, datasets
        text = table(summary)
        print(text)
        t = summary["target"]
        print(
            f"demo: target {t['target_fps']:g} fps ({t['target_ms']:.1f} ms): {t['on_time'] * 100:.0f} % of "
            f"{t['frames']} frames on time, median frame time {t['wall_p50']:.1f} ms; {summary.get('fps') or 0:.1f} fps, "
            f"{summary['points']['mean']:.0f} points per eye; wrote {out}/flight_left.png, flight_right.png"
            + (f", {plot.name}" if plot else ""),
            flush=True,
        )
        c.shutdown()
        launcher.wait(timeout=30)
    except ApiError as exc:
        raise UserError(f"the demo's run did not answer: {exc}") from None
    finally:
        stop_launcher(launcher)
    code = launcher.returncode
    still_scale = args.still_scale if args.still_scale > 0 else args.scale
    launcher, info = _start(datasets, "simulated", still_scale, args.memory, base, STILLS_RUN)
    try:
        c = Client(info, timeout=60)
        _wait_loaded(c, 120)
        for eye in ("left", "right"):
            png = c.screenshot(eye, out / f"{eye}.png")
        size = struct.unpack(">II", png[16:24])  # the PNG header's width and height
        print(f"demo: overview stills at {size[0]}x{size[1]} per eye: {out}/left.png, right.png", flush=True)
        measured = _measure(c, datasets, out)
        if measured:
            summary["measurement"] = measured
        summary["stills"] = {"scale": still_scale, "eye_size": size}
        c.shutdown()
        launcher.wait(timeout=30)
    except ApiError as exc:
        raise UserError(f"the demo's stills run did not answer: {exc}") from None
    finally:
        stop_launcher(launcher)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    (out / "summary.txt").write_text(text + "\n")
    code = code or launcher.returncode
    print(f"demo: wrote {out}/summary.json; stopped cleanly (exit {code})", flush=True)
    return 0 if code == 0 else 1


#: the stills run: the overview pose from the first frame, every node in view (no budget control)
STILLS_RUN = ("--path", "overview", "--set", "dynamic_budget=off", "--set", "budget=3000000")


def _start(datasets: list[str], hmd: str, scale: float, memory: str, base: Path, extra: tuple):
    """``pcvr run`` as a child in its own session; (process, run info) once it has written its run file."""
    cmd = [sys.executable, "-m", "services.launcher.cli", "run", *datasets, "--hmd", hmd, "--scale", str(scale)]
    cmd += ["--memory", memory, "--quiet", "--run-base", str(base), *extra]
    launcher = subprocess.Popen(cmd, start_new_session=True)
    info = _find_run(base, launcher.pid, time.monotonic() + 60)
    if info is None:
        stop_launcher(launcher)
        raise UserError("the launcher did not come up within 60 s (see its log under " + str(base) + ").")
    print(f"demo: run {info.run_id} started ({hmd} HMD, scale {scale}); log {info.run_dir}/pcvr.log", flush=True)
    return launcher, info


def _wait_loaded(c, timeout: float) -> None:
    """Wait until the frames draw all they will (points stop growing over two frames and a second)."""
    _wait_frames(c, 2, timeout)
    deadline, last = time.monotonic() + timeout, (-1, -1)
    while time.monotonic() < deadline:
        time.sleep(1.0)
        s = c.status()
        now = (s.frames, int(s.recent.get("points", {}).get("max", 0)))
        if now[1] > 0 and now[1] == last[1] and now[0] >= last[0] + 2:
            break
        if now[1] != last[1]:
            last = now


SOFTWARE_RASTERIZERS = ("llvmpipe", "softpipe")
HZ = 90.0


def _reachable_target(c) -> dict:
    """The target frame rate for the flight: 90 Hz on a GPU; on a software rasterizer one it can
    reach (see the module doc). Returns the target and how it was chosen."""
    counters = c.status().services.get("render", {}).get("counters", {})
    renderer = str(counters.get("gl_renderer", ""))
    software = any(s in renderer.lower() for s in SOFTWARE_RASTERIZERS)
    if not software:
        c.config_set("target_fps", HZ)
        return {"target_fps": HZ, "target_ms": 1e3 / HZ, "gl_renderer": renderer, "software": False}
    print(
        f"demo: software rasterizer ({renderer}): {HZ:g} Hz is out of its reach; finding a frame rate it can hold",
        flush=True,
    )
    c.config_set("dynamic_budget", True)
    c.config_set("target_fps", 240.0)
    floor_ms, deadline = None, time.monotonic() + 30.0
    while time.monotonic() < deadline:
        time.sleep(0.5)
        if c.status().frame.get("budget_limit") == "floor":
            first = c.status().frames
            while c.status().frames < first + 10 and time.monotonic() < deadline:
                time.sleep(0.2)
            floor_ms = c.stats(10, past=True).wall_ms.get("p50")  # frames drawn at the floor
            break
    if floor_ms is None:  # never settled at the floor: take what frames cost now
        floor_ms = c.stats(10, past=True).wall_ms.get("p50") or 4e3 / HZ
    floor_ms = float(floor_ms)
    divisor = max(1, int(np.ceil(1.5 * floor_ms * HZ / 1e3)))
    fps = HZ / divisor
    c.config_set("target_fps", max(fps, 1.0))
    print(
        f"demo: frames take {floor_ms:.1f} ms at the budget's floor; holding {fps:g} fps "
        f"(every {divisor} vsyncs of {HZ:g} Hz)",
        flush=True,
    )
    return {
        "target_fps": fps,
        "target_ms": 1e3 / fps,
        "gl_renderer": renderer,
        "software": True,
        "floor_frame_ms": floor_ms,
    }


class FrameRecorder:
    """Every ``frame_stats`` render publishes, from now until ``stop()`` (a background thread)."""

    def __init__(self, info):
        import threading

        import zmq

        from protocol import messages as M

        self._sock = zmq.Context.instance().socket(zmq.SUB)
        self._sock.setsockopt(zmq.RCVHWM, 100_000)
        self._sock.setsockopt(zmq.LINGER, 0)
        self._sock.setsockopt(zmq.SUBSCRIBE, M.FrameStats.TYPE.encode())
        self._sock.connect(info.addresses["render_pub"])
        self.frames: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="demo-frames", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import logging

        from services.runtime.transport import receive

        log = logging.getLogger("demo")
        while not self._stop.is_set():
            if self._sock.poll(100):
                self.frames.extend(msg for _, msg in receive(self._sock, log))

    def stop(self) -> list:
        self._stop.set()
        self._thread.join(timeout=5)
        self._sock.close(0)
        return self.frames


def on_time(frames: list, target_ms: float) -> dict:
    """The fraction of frames whose work fit the target's period (``wall_ms`` <= ``target_ms``)."""
    wall = np.array([f.wall_ms for f in frames if np.isfinite(f.wall_ms)], np.float64)
    return {
        "frames": int(len(wall)),
        "on_time": float((wall <= target_ms).mean()) if len(wall) else 0.0,
        "wall_p50": float(np.median(wall)) if len(wall) else float("nan"),
    }


def frame_time_plot(frames: list, target: dict, path: Path) -> Path | None:
    """Frame time and budget of every frame of the flight, the target marked (matplotlib, if any)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    if not frames:
        return None
    f = np.array([x.frame for x in frames]) - frames[0].frame
    fig, ax = plt.subplots(figsize=(9, 3.5), dpi=90)
    t = target["target_ms"]
    ax.axhline(t, color="g", lw=1.0, label=f"target {target['target_fps']:g} fps ({t:.1f} ms)")
    ax.plot(f, [x.wall_ms for x in frames], lw=0.7, color="tab:blue", label="frame time (wall_ms)")
    ax.set_xlabel("frame")
    ax.set_ylabel("ms")
    ax.set_ylim(0, None)
    b = ax.twinx()
    b.plot(f, [x.budget / 1e3 for x in frames], lw=0.8, color="tab:orange", label="budget")
    b.set_ylabel("budget [k points]")
    b.set_ylim(0, None)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = b.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper right")
    kind = f"software rasterizer ({target['gl_renderer']})" if target.get("software") else target["gl_renderer"]
    ax.set_title(f"pcvr demo: the flight's frame times on {kind}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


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
