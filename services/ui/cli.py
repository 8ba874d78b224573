"""`pcvr ui`: attach the desktop control panel (services/ui, Qt) to a running pcvr.

    pcvr ui                          the newest live run
    pcvr ui --run RUNDIR|RUNFILE     a given run
    pcvr ui --endpoint ADDR          a given API endpoint (tcp://127.0.0.1:5555)
    pcvr ui --endpoint ADDR --key-file FILE   a run on another machine (its api.key, copied)
    pcvr ui --screenshot panel.png   render the panel offscreen to a PNG and exit

Qt is imported only inside :func:`run` (through services.ui), so `pcvr --help` stays cheap and
the launcher package keeps its no-Qt contract. No run, no reply, no display, no PySide6: one
sentence and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys

from protocol import exit_codes


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--run", default=None, metavar="RUNFILE", help="run directory or run file (default: the newest live run)"
    )
    p.add_argument("--endpoint", default=None, metavar="ADDR", help="API endpoint instead of a run file")
    p.add_argument(
        "--key-file", default=None, metavar="FILE", help="the run's API key (default: the one its run file names)"
    )
    p.add_argument(
        "--screenshot",
        default=None,
        metavar="PNG",
        help="render the panel offscreen (filled from the run) to this PNG file and exit",
    )
    p.add_argument(
        "--shots",
        default=None,
        metavar="DIR",
        help="where the eye screenshot buttons save PNGs (default ./pcvr-screenshots)",
    )
    p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for each API reply")


def no_display_reason(env=os.environ, platform: str = sys.platform) -> str | None:
    """Why no window can open here, or None (offscreen rendering always can)."""
    qpa = env.get("QT_QPA_PLATFORM", "")
    if qpa.startswith("offscreen") or qpa.startswith("minimal"):
        return None
    if platform.startswith("linux") and not env.get("DISPLAY") and not env.get("WAYLAND_DISPLAY") and not qpa:
        return (
            "no display is available (DISPLAY and WAYLAND_DISPLAY are unset): run it on a desktop, "
            "set QT_QPA_PLATFORM=offscreen, or use --screenshot PNG."
        )
    return None


def _fail(text: str) -> int:
    print(f"pcvr ui: {text}", file=sys.stderr)
    return exit_codes.USER_ERROR


def run(args: argparse.Namespace) -> int:
    if importlib.util.find_spec("PySide6") is None:
        return _fail('the control panel needs PySide6 (pip install "PySide6-Essentials>=6.5,<7").')
    if args.screenshot:
        os.environ["QT_QPA_PLATFORM"] = "offscreen"
    else:
        why = no_display_reason()
        if why:
            return _fail(why)
    from services.launcher.client import ApiError
    from services.ui.model import PanelModel

    try:
        model = PanelModel.attach(args.run, endpoint=args.endpoint, timeout=args.timeout, key_file=args.key_file)
    except (ApiError, OSError, ValueError) as exc:
        return _fail(str(exc) if isinstance(exc, ApiError) else f"cannot read the run file {args.run!r}: {exc}.")
    try:
        model.refresh_status()
    except ApiError as exc:
        model.close()
        return _fail(str(exc))
    from services.ui.app import main

    try:
        return main(model, screenshot=args.screenshot, shots_dir=args.shots)
    finally:
        model.close()
