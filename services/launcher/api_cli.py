"""`pcvr api ...`: the socket API on the command line, printing JSON (the newest run by default).

pcvr api status
pcvr api config get [KEY]
pcvr api config set KEY VALUE
pcvr api pose X Y Z [--yaw DEG] [--pitch DEG]
pcvr api play [orbit|flyover|overview|FILE] [--speed S] [--once]
pcvr api stats --frames N
pcvr api screenshot --eye left|right -o F.png
pcvr api input KIND CODE [VALUE...]
pcvr api measure pick X Y Z [--cloud N] [--scene] [--radius R] [--resident]
pcvr api measure ray OX OY OZ DX DY DZ [--radius R | --radius-px PX] [--world] [--all]
pcvr api measure distance A B
pcvr api measure list | clear
pcvr api transform CLOUD [--scale S] [--rotate-z DEG] [--pivot X Y Z] [--reset]
pcvr api navigate [--translate X Y Z] [--yaw DEG] [--teleport X Y Z] [--reset]
pcvr api shutdown
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from services.runtime.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run", default=None, help="run directory or run file (default: the newest live run)")
    p.add_argument("--endpoint", default=None, help="API endpoint instead of a run file")
    p.add_argument(
        "--key-file",
        default=None,
        metavar="FILE",
        help="the run's API key, to sign requests (default: the one its run file names)",
    )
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
    ms = sub.add_parser("measure", help="pick points (snapped to the data) and measure distances")
    msub = ms.add_subparsers(dest="measure_op", required=True, help="pick, ray, distance, list or clear")
    mp = msub.add_parser(
        "pick", help="snap a coordinate to the nearest data point (default: world coordinates of the dataset)"
    )
    for n in ("x", "y", "z"):
        mp.add_argument(n, type=float, help=f"{n.upper()} of the coordinate to snap")
    mp.add_argument("--cloud", type=int, default=None, help="cloud index (default: every cloud)")
    mp.add_argument(
        "--scene", action="store_true", help="X Y Z are scene coordinates (as in `pose`), not the dataset's"
    )
    mp.add_argument("--radius", type=float, default=None, help="farthest snap in world units (default 1)")
    mp.add_argument(
        "--resident", action="store_true", help="only the nodes render has resident (default: the whole dataset)"
    )
    mr = msub.add_parser("ray", help="the first data point along a ray (default: scene coordinates, resident nodes)")
    for n in ("ox", "oy", "oz", "dx", "dy", "dz"):
        mr.add_argument(n, type=float, help=f"ray {'origin' if n[0] == 'o' else 'direction'} {n[1].upper()}")
    mr.add_argument("--radius", type=float, default=None, help="pick radius in world units around the ray")
    mr.add_argument(
        "--radius-px", type=float, default=None, help="pick radius in pixels of the current view (default 6)"
    )
    mr.add_argument("--world", action="store_true", help="the ray is in the dataset's world coordinates")
    mr.add_argument("--all", action="store_true", help="search the whole dataset, not only resident nodes")
    mr.add_argument("--cloud", type=int, default=None, help="cloud index (default: every cloud)")
    md = msub.add_parser("distance", help="distance between two picked points (dx dy dz, horizontal, vertical, slope)")
    md.add_argument("a", help="first point id, e.g. p1")
    md.add_argument("b", help="second point id")
    msub.add_parser("list", help="every picked point and measurement")
    msub.add_parser("clear", help="forget the points and measurements")
    tr = sub.add_parser("transform", help="scale and rotate a cloud (about its centre or a pivot)")
    tr.add_argument("cloud", type=int, help="cloud index (0 = the first dataset)")
    tr.add_argument("--scale", type=float, default=None, help="scale factor")
    tr.add_argument("--rotate-z", type=float, default=None, help="degrees about the vertical axis")
    tr.add_argument(
        "--pivot",
        nargs=3,
        type=float,
        default=None,
        metavar=("X", "Y", "Z"),
        help="scene coordinates (default: the cloud's centre)",
    )
    tr.add_argument("--reset", action="store_true", help="back to the original placement (before --scale/--rotate-z)")
    nv = sub.add_parser("navigate", help="move the viewer (any HMD): translate, turn, teleport")
    nv.add_argument("--translate", nargs=3, type=float, default=None, metavar=("X", "Y", "Z"), help="scene units")
    nv.add_argument("--yaw", type=float, default=None, help="degrees, positive turns left")
    nv.add_argument(
        "--teleport",
        nargs=3,
        type=float,
        default=None,
        metavar=("X", "Y", "Z"),
        help="put the head at this scene point",
    )
    nv.add_argument("--reset", action="store_true", help="back to the starting place")
    sub.add_parser("shutdown", help="stop every service and clean up")


def run(args: argparse.Namespace) -> int:
    from protocol import codec
    from services.launcher.client import ApiError, Client

    try:
        c = Client(args.run, endpoint=args.endpoint, timeout=args.timeout, key_file=args.key_file)
        cmd = args.api_command
        if cmd == "status":
            out = c.status()
        elif cmd == "config":
            out = c.config_get(args.key) if args.config_op == "get" else c.config_set(args.key, args.value)
        elif cmd == "pose":
            out = c.pose(args.xyz, args.yaw, args.pitch)
        elif cmd == "play":
            out = c.path_play(args.path, speed=args.speed, loop=not args.once)
        elif cmd == "stats":
            out = c.stats(args.frames, args.past)
        elif cmd == "screenshot":
            out_dir = os.path.dirname(os.path.abspath(args.output))
            if not os.path.isdir(out_dir):
                raise UserError(f"cannot write {args.output}: the directory {out_dir} does not exist.")
            png = c.screenshot(args.eye)
            try:
                with open(args.output, "wb") as f:
                    f.write(png)
            except OSError as exc:
                raise UserError(f"cannot write {args.output} ({exc.strerror}).") from None
            out = {"eye": args.eye, "output": args.output, "bytes": len(png)}
        elif cmd == "input":
            out = c.send_input(args.kind, args.code, args.value)
        elif cmd == "measure":
            op = args.measure_op
            if op == "pick":
                out = c.pick(
                    (args.x, args.y, args.z),
                    cloud=args.cloud,
                    frame="scene" if args.scene else "world",
                    radius=args.radius,
                    scope="resident" if args.resident else "all",
                )
            elif op == "ray":
                out = c.pick_ray(
                    (args.ox, args.oy, args.oz),
                    (args.dx, args.dy, args.dz),
                    frame="world" if args.world else "scene",
                    radius=args.radius,
                    radius_px=args.radius_px,
                    scope="all" if args.all else "resident",
                    cloud=args.cloud,
                )
            elif op == "distance":
                out = c.measure(args.a, args.b)
            elif op == "list":
                out = c.measurements()
            else:
                out = c.measure_clear()
        elif cmd == "transform":
            out = c.transform(args.cloud, scale=args.scale, rotate_z=args.rotate_z, pivot=args.pivot, reset=args.reset)
        elif cmd == "navigate":
            out = c.navigate(translate=args.translate, yaw=args.yaw, teleport=args.teleport, reset=args.reset)
        else:
            out = c.shutdown()
    except ApiError as exc:
        print(json.dumps({"status": "error", "error": str(exc)}))
        raise UserError(str(exc)) from None
    if not isinstance(out, dict):  # a typed reply of protocol.api: its fields, as on the wire
        out = codec.body_of(out)
    try:
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
        sys.stdout.flush()
    except BrokenPipeError:  # `pcvr api status | head`
        sys.stdout = open(os.devnull, "w")
    return 0
