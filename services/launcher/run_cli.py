"""`pcvr run DATASET...`: start every service on one or more datasets and supervise them.

A DATASET is a built dataset directory, or a raw point file that is built once and cached.
Runs in the foreground until Ctrl-C, SIGTERM or ``pcvr api shutdown``; exits 3 when the chosen
HMD cannot run here (one sentence says why).
"""

from __future__ import annotations

import argparse
import sys

from protocol import config as cfg
from protocol import exit_codes
from services.interaction.bindings import DESKTOP_HELP
from services.launcher.cli import HelpFormatter
from services.launcher.supervisor import RENDER_NICENESS
from services.render.hmd import KINDS, probe
from services.runtime.cache_options import add_cache_arguments, apply_cache_arguments
from services.runtime.errors import UserError


class RunHelpFormatter(HelpFormatter, argparse.RawDescriptionHelpFormatter):
    """The options' defaults, and the desktop view's bindings as a table (not reflowed)."""


def window_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--window takes WIDTHxHEIGHT, e.g. 1280x800, not {text!r}") from None
    if not (64 <= w <= 16384 and 64 <= h <= 16384):
        raise argparse.ArgumentTypeError(f"--window sides must be 64..16384 pixels, not {text!r}")
    return w, h


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.formatter_class = RunHelpFormatter
    p.epilog = DESKTOP_HELP
    p.add_argument(
        "datasets",
        nargs="+",
        metavar="DATASET",
        help="dataset directories, their s3:// or http(s):// URLs, or point files",
    )
    p.add_argument(
        "--hmd",
        choices=KINDS,
        default="simulated",
        help="where poses come from and images go: desktop is a mono view in a resizable window, "
        "desktop-stereo the simulated headset's two eyes side by side",
    )
    p.add_argument(
        "--window",
        type=window_size,
        default=(1280, 800),
        metavar="WxH",
        help="--hmd desktop: the size the window opens at (it renders at the window's size, resized or not)",
    )
    p.add_argument(
        "--scale",
        type=float,
        default=0.15,
        help="render size as a fraction of the headset's per-eye resolution (Vive 1080x1200)",
    )
    p.add_argument("--path", default=None, help="simulated head path: overview, orbit, flyover or a JSON/CSV file")
    p.add_argument("--speed", type=float, default=1.0, help="head path playback speed")
    p.add_argument("--memory", default="256M", help="shared-memory budget of the point pool, all clouds together")
    p.add_argument(
        "--transport", choices=("ipc", "tcp"), default="ipc", help="ipc:// sockets in the run dir, or tcp://127.0.0.1"
    )
    p.add_argument(
        "--api",
        default=None,
        metavar="ENDPOINT",
        help="API endpoint, e.g. tcp://127.0.0.1:5555; unset: ipc in the run dir",
    )
    p.add_argument(
        "--key-file",
        default=None,
        metavar="FILE",
        help="the API key (mode 0600): every API request must be signed with it; unset, an API bound "
        "beyond 127.0.0.1/ipc gets a new key in the run directory",
    )
    p.add_argument(
        "--run-base",
        default=None,
        help="directory holding run directories; unset: $PCVR_RUN_BASE, $XDG_RUNTIME_DIR/pcvr or /tmp/pcvr-UID",
    )
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="initial config value (repeatable)")
    p.add_argument(
        "--command-timeout",
        type=float,
        default=15.0,
        help="seconds an API request for render or interaction may wait for its answer (held while the service restarts)",
    )
    p.add_argument(
        "--hang-timeout", type=float, default=5.0, help="seconds without a heartbeat before a service is restarted"
    )
    p.add_argument(
        "--render-niceness",
        type=int,
        default=RENDER_NICENESS,
        metavar="N",
        help="CPU priority render asks for, as a niceness below the launcher's (-20..0; 0: the same): other "
        "processes then cannot delay its frames. Below 0 needs CAP_SYS_NICE or RLIMIT_NICE (README, "
        "'CPU priority'); without them render runs at the launcher's priority and the log says so. "
        "lod, loader and interaction always run 5 nicer",
    )
    p.add_argument(
        "--no-fork-server",
        action="store_true",
        help="restart a dead loader, lod or interaction from a fresh interpreter (1-4 CPU-seconds of imports and "
        "kernels on the cores render draws with) instead of forking it from the fork server, a process that holds "
        "their code (about 200 MB) and starts one in a tenth of a second",
    )
    p.add_argument(
        "--pipeline",
        choices=("auto", "simple"),
        default="auto",
        help="auto: the multi-pass pipeline; simple: the runtime's minimal GL_POINTS pass (isolates runtime costs)",
    )
    p.add_argument("--quiet", action="store_true", help="log only to the run's log file")
    add_cache_arguments(p)


def parse_sets(items: list[str]) -> dict:
    out = {}
    for item in items:
        if "=" not in item:
            raise UserError(f"--set needs KEY=VALUE, got {item!r}.")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    try:
        return cfg.validate(out)
    except cfg.ConfigError as exc:
        raise UserError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    why = probe(args.hmd)
    if why:
        print(f"pcvr run: {why}", file=sys.stderr)
        return exit_codes.UNAVAILABLE
    if args.scale <= 0 or args.scale > 4:
        raise UserError(f"--scale must be in (0, 4], got {args.scale}.")
    apply_cache_arguments(args)  # the services inherit the environment
    from services.launcher.launcher import Launcher

    launcher = Launcher(
        args.datasets,
        hmd=args.hmd,
        scale=args.scale,
        window=tuple(args.window),
        path=args.path,
        speed=args.speed,
        memory=args.memory,
        transport=args.transport,
        api_endpoint=args.api,
        base=args.run_base,
        config=parse_sets(args.set),
        hang_timeout=args.hang_timeout,
        console=not args.quiet,
        pipeline=args.pipeline,
        command_timeout=args.command_timeout,
        key_file=args.key_file,
        render_niceness=args.render_niceness,
        fork_server=not args.no_fork_server,
    )
    return launcher.serve()
