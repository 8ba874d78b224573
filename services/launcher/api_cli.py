"""`pcvr api ...`: the socket API on the command line, printing JSON (the newest run by default).

    pcvr api status
    pcvr api config get [KEY]
    pcvr api config set KEY VALUE
    pcvr api pose X Y Z [--yaw DEG] [--pitch DEG]
    pcvr api play [orbit|flyover|overview|FILE] [--speed S] [--once]
    pcvr api stats --frames N
    pcvr api screenshot --eye left|right -o F.png
    pcvr api input KIND CODE [VALUE...]
    pcvr api shutdown
"""
from __future__ import annotations

import argparse
import json
import os
import sys

from services.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run", default=None, help="run directory or run file (default: the newest live run)")
    p.add_argument("--endpoint", default=None, help="API endpoint instead of a run file")
    p.add_argument("--timeout", type=float, default=20.0, help="seconds to wait for a reply")
    sub = p.add_subparsers(dest="api_command", metavar="REQUEST", required=True, help="what to ask the running pcvr")
    sub.add_parser("status", help="services, pids, heartbeats, recent frame times")
    c = sub.add_parser("config", help="get or set runtime config")
    csub = c.add_subparsers(dest="config_op", required=True, help="get or set")
    g = csub.add_parser("get", help="print one key (with its help) or every value")
    g.add_argument("key", nargs="?", help="config key, e.g. edl.strength (default: all)")
    s = csub.add_parser("set", help="change one key (validated)")
    s.add_argument("key", help="config key")
    s.add_argument("value", help="new value, e.g. on, 4, 0.5, classification")
    ps = sub.add_parser("pose", help="hold the simulated head at a position (scene coordinates)")
    ps.add_argument("xyz", nargs=3, type=float, help="head position X Y Z in scene units")
    ps.add_argument("--yaw", type=float, default=0.0, help="degrees; 0 looks along +y, positive turns left")
    ps.add_argument("--pitch", type=float, default=0.0, help="degrees; positive looks up")
    pl = sub.add_parser("play", help="play a head path on the simulated HMD")
    pl.add_argument("path", nargs="?", default="orbit", help="overview, orbit, flyover, or a JSON/CSV head path file")
    pl.add_argument("--speed", type=float, default=1.0, help="playback speed")
    pl.add_argument("--once", action="store_true", help="play once instead of looping")
    st = sub.add_parser("stats", help="frame stats over the next N frames")
    st.add_argument("--frames", type=int, default=90, help="number of frames to summarise")
    st.add_argument("--past", action="store_true", help="the last N frames already rendered, instead of the next N")
    sc = sub.add_parser("screenshot", help="one eye as PNG")
    sc.add_argument("--eye", choices=("left", "right"), default="left", help="which eye")
    sc.add_argument("-o", "--output", required=True, help="PNG file to write")
    ip = sub.add_parser("input", help="send an input event to the interaction service")
    ip.add_argument("kind", choices=("key", "button", "axis", "move"), help="event kind")
    ip.add_argument("code", help="key or button name, e.g. w, c, trigger")
    ip.add_argument("value", nargs="*", type=float, help="pressed (1/0) or axis values")
    sub.add_parser("shutdown", help="stop every service and clean up")


def run(args: argparse.Namespace) -> int:
    from services.launcher.client import ApiError, Client
    try:
        c = Client(args.run, endpoint=args.endpoint, timeout=args.timeout)
        cmd = args.api_command
        if cmd == "status":
            out = c.status()
        elif cmd == "config":
            out = c.config_get(args.key) if args.config_op == "get" else c.config_set(args.key, args.value)
        elif cmd == "pose":
            out = c.pose(args.xyz, args.yaw, args.pitch)
        elif cmd == "play":
            out = c.path_play(args.path, args.speed, not args.once)
        elif cmd == "stats":
            out = c.stats(args.frames, args.past)
        elif cmd == "screenshot":
            png = c.screenshot(args.eye, args.output)
            out = {"eye": args.eye, "output": args.output, "bytes": len(png)}
        elif cmd == "input":
            out = c.send_input(args.kind, args.code, args.value)
        else:
            out = c.shutdown()
    except ApiError as exc:
        print(json.dumps({"status": "error", "error": str(exc)}))
        raise UserError(str(exc)) from None
    try:
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
        sys.stdout.flush()
    except BrokenPipeError:            # `pcvr api status | head`
        sys.stdout = open(os.devnull, "w")
    return 0
