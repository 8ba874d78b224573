"""The launcher: sets a run up, supervises the services, serves the socket API, cleans up.

Set-up: a per-run directory (sockets, run file, config, log), the scene arrangement, and the
shared-memory pool, created *here* (not in the loader) so the launcher can always unlink it: on
Ctrl-C, SIGTERM, ``shutdown`` over the API, and after a ``kill -9`` of any child. It also unlinks
every other /dev/shm segment carrying the run's prefix, and on start the segments of earlier runs
whose launcher is gone.

Then one loop, never blocking for long: API requests (JSON over ROUTER, see :mod:`api`),
heartbeats and command replies from the services, frame stats from render, config actions from
interaction; every 250 ms a supervision check (restart dead or hung services), every second the
full config on ``control`` (so a restarted service catches up), every 10 s one log line per service
saying what it is doing.
"""
from __future__ import annotations

import json
import logging
import os
import shutil
import signal
import time
from collections import deque
from pathlib import Path

import zmq

from protocol import config as cfg
from protocol import messages as M
from protocol import shm
from protocol.addresses import (CONFIG_FILE, LOG_FILE, RUN_FILE, SERVICES, SHM_PREFIX, RunInfo, find_runs, make_addresses,
                                new_run_id, pid_alive, run_base)
from protocol.transport import drain, send, send_msg
from services.errors import UserError
from services.inbox import decoded
from services.launcher import api
from services.launcher.scene import arrange, ensure_dataset, parse_size, pool_spec
from services.launcher.supervisor import Supervisor

log = logging.getLogger("launcher")


PID_MAX = 1 << 22   # Linux's largest pid: longer numbers in a segment name are not pids


def clean_stale_segments() -> list[str]:
    """Segments named ``pcvr_<launcher pid>_...`` whose launcher is gone (any run base)."""
    gone = []
    for name in shm.segments(SHM_PREFIX):
        head = name[len(SHM_PREFIX):].split("_", 1)[0]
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


class Launcher:
    def __init__(self, datasets: list[str], *, hmd: str = "simulated", scale: float = 0.15,
                 path: str | None = None, speed: float = 1.0, memory: str | int = "256M",
                 transport: str = "ipc", api_endpoint: str | None = None, base: str | None = None,
                 config: dict | None = None, hang_timeout: float = 5.0, console: bool = True,
                 pipeline: str = "auto", command_timeout: float = 15.0):
        self.datasets = [os.path.abspath(ensure_dataset(d)) for d in datasets]   # fail before creating anything
        scene = arrange(self.datasets)
        self.base = Path(base) if base else run_base()
        try:
            self.base.mkdir(parents=True, exist_ok=True)
            if not os.access(self.base, os.W_OK):
                raise PermissionError(13, "not writable")
        except OSError as exc:
            raise UserError(f"cannot hold run directories in {self.base} ({exc.strerror or exc}); "
                            "choose another with --run-base.") from None
        self.run_id = new_run_id()
        self.run_dir = self.base / self.run_id
        # every user mistake (endpoints, sizes) fails here, before a segment exists or a service starts
        addresses = self._addresses(transport, api_endpoint)
        memory_bytes = parse_size(memory)
        self.run_dir.mkdir(parents=True)
        self._setup_logging(console)
        clean_stale_runs(self.base)
        self.config = cfg.merged(cfg.defaults(), config or {})
        self.config_seq = 1
        # the launcher's pid in the name lets any later launcher remove it if this one is killed -9
        self.prefix = f"{SHM_PREFIX}{os.getpid()}_{self.run_id.replace('-', '')}_"
        self.pool_spec = pool_spec(self.datasets, self.prefix, memory_bytes)
        self.info = RunInfo(run_id=self.run_id, run_dir=str(self.run_dir), addresses=addresses,
                            datasets=self.datasets, shm_prefix=self.prefix, pool=self.pool_spec.to_dict(),
                            launcher_pid=os.getpid(), hmd=hmd,
                            options={"scale": scale, "path": path, "speed": speed, "memory": memory_bytes,
                                     "hang_timeout": hang_timeout, "pipeline": pipeline},
                            scene=scene, started=time.time())
        self.write_config()
        self.ctx = zmq.Context.instance()
        try:
            self._sockets()
        except zmq.ZMQError as exc:
            self._abandon()
            raise UserError(f"cannot bind the {self._binding} socket at {addresses[self._binding]} ({str(exc.strerror).split(' (addr=')[0]}).") from None
        try:
            self.pool = shm.Pool.create(self.pool_spec)      # reserves every page (no SIGBUS later)
        except shm.ShmError as exc:
            self._abandon()
            raise UserError(f"{str(exc).rstrip('.')}; use a smaller --memory.") from None
        try:
            log.info("run %s: %d dataset(s), pool %s = %d slots x %d KiB (%.0f MiB)", self.run_id, len(self.datasets),
                     self.pool_spec.name, self.pool_spec.slots, self.pool_spec.slot_bytes // 1024,
                     self.pool_spec.nbytes / 2**20)
            self.sup = Supervisor(SERVICES, str(self.run_dir), str(self.run_dir / LOG_FILE),
                                  hang_timeout=hang_timeout, on_change=self.write_run_file)
        except BaseException:          # Ctrl-C right after the pool exists: nobody else would remove it
            self.pool.close()
            shm.unlink(self.pool_spec.name)
            self._abandon()
            raise
        self.frames: deque = deque(maxlen=20000)      # (arrival monotonic, FrameStats body)
        self.frames_seen = 0
        self.last_pose: dict | None = None
        self.pending: dict[str, dict] = {}            # command id -> API request waiting for a service
        self.command_timeout = float(command_timeout)  # seconds a command may wait (held + answer)
        self.waiting_stats: list[dict] = []
        self.stopping = False
        self.exit_code = 0
        self.started = time.monotonic()

    # ---- set-up -------------------------------------------------------------------------------
    def _abandon(self) -> None:
        """Undo what __init__ made before a start-up failure: sockets, log file, run directory."""
        self.ctx.destroy(linger=0)
        self._remove_socket_files()
        for h in logging.getLogger().handlers:
            h.close()
        logging.getLogger().handlers[:] = []
        sock_dir = Path(next(iter(self.info.addresses.values()))[6:]).parent
        if sock_dir != self.run_dir and sock_dir.name == self.run_dir.name:
            shutil.rmtree(sock_dir, ignore_errors=True)
        shutil.rmtree(self.run_dir, ignore_errors=True)

    def _setup_logging(self, console: bool) -> None:
        fmt = logging.Formatter("%(asctime)s.%(msecs)03d %(name)-11s %(message)s", "%H:%M:%S")
        fh = logging.FileHandler(self.run_dir / LOG_FILE)
        fh.setFormatter(fmt)
        root = logging.getLogger()
        root.handlers[:] = [fh]
        if console:
            ch = logging.StreamHandler()
            ch.setFormatter(fmt)
            root.addHandler(ch)
        root.setLevel(logging.INFO)

    def _addresses(self, transport: str, api_endpoint: str | None) -> dict[str, str]:
        """Every endpoint of the run, or one sentence saying which option to change."""
        try:
            addresses = make_addresses(self.run_dir, transport, api=api_endpoint)
        except (ValueError, OSError) as exc:
            raise UserError(f"cannot make {transport} sockets for the run directory {self.run_dir} "
                            f"({str(exc).rstrip('.')}); use a shorter --run-base or --transport tcp.") from None
        limit = getattr(zmq, "IPC_PATH_MAX_LEN", 107) or 107
        for name, addr in addresses.items():
            if addr.startswith("ipc://") and len(addr[6:].encode()) > limit:
                hint = "a shorter --api path or tcp://127.0.0.1:PORT" if name == "api" and api_endpoint else \
                    "a shorter --run-base or --transport tcp"
                raise UserError(f"the ipc path {addr[6:]} is {len(addr[6:].encode())} bytes, longer than a unix "
                                f"socket allows ({limit}); use {hint}.")
            if "://" not in addr:
                raise UserError(f"--api {addr!r} is not a ZeroMQ endpoint (e.g. tcp://127.0.0.1:5555 or ipc:///tmp/pcvr-api.sock).")
        return addresses

    def _remove_socket_files(self) -> None:
        for addr in self.info.addresses.values():
            if addr.startswith("ipc://"):
                Path(addr[6:]).unlink(missing_ok=True)

    def _sockets(self) -> None:
        a = self.info.addresses

        def sock(kind, name, bind, subs=()):
            self._binding = name
            s = self.ctx.socket(kind)
            s.setsockopt(zmq.LINGER, 0)
            for t in subs:
                s.setsockopt(zmq.SUBSCRIBE, t.encode())
            (s.bind if bind else s.connect)(a[name])
            return s
        self.api = sock(zmq.ROUTER, "api", True)
        self.control = sock(zmq.PUB, "control", True)
        self.inbox = sock(zmq.PULL, "launcher_in", True)
        self.render_sub = sock(zmq.SUB, "render_pub", False, (M.FrameStats.TYPE, M.Pose.TYPE))
        self.actions = sock(zmq.SUB, "interaction_pub", False, (M.Action.TYPE,))

    def write_run_file(self) -> None:
        self.info.pids = {"launcher": os.getpid(), **self.sup.pids()} if hasattr(self, "sup") else {"launcher": os.getpid()}
        self.info.write()

    def write_config(self) -> None:
        p = self.run_dir / CONFIG_FILE
        tmp = p.with_suffix(".tmp")
        tmp.write_text(json.dumps({k: (None if isinstance(v, float) and v != v else v) for k, v in self.config.items()}))
        os.replace(tmp, p)

    # ---- config -------------------------------------------------------------------------------
    def set_config(self, changes: dict) -> dict:
        """Validate and apply; raises ConfigError (nothing applied) on the first bad entry."""
        parsed = cfg.validate(changes)
        changed = {k: v for k, v in parsed.items() if not (self.config.get(k) == v or (v != v and self.config.get(k) != self.config.get(k)))}
        if changed:
            self.config.update(changed)
            self.config_seq += 1
            self.write_config()
            self.publish_config(list(changed))
            log.info("config: %s", ", ".join(f"{k}={v}" for k, v in changed.items()))
        return changed

    def publish_config(self, changed=()) -> None:
        send_msg(self.control, M.Config(dict(self.config), self.config_seq, list(changed)), sender="launcher")

    # ---- commands to services -----------------------------------------------------------------
    def forward(self, target: str, name: str, args: dict, request: dict, timeout: float | None = None) -> None:
        """Send a command to ``target`` and answer ``request`` with its reply.

        A service that has not yet sent a heartbeat since it (re)started is not listening on
        ``control`` yet (PUB/SUB would lose the command): the command is *held* and sent on its
        first heartbeat. A command sent to a process that then dies is held again for the next
        one. Held past its deadline, the request is refused with one sentence.
        """
        timeout = self.command_timeout if timeout is None else timeout
        cmd_env = M.envelope(M.Command(target, name, args), sender="launcher", id=f"cmd-{request['env'].id}-{time.monotonic_ns()}")
        child = self.sup.children[target]
        if child.fatal:
            self.reply(request, error=f"{target} is not running ({child.fatal}).")
            return
        self.pending[cmd_env.id] = {**request, "deadline": time.monotonic() + timeout, "target": target,
                                    "cmd": cmd_env, "pid": 0}
        self._send_held()

    def _send_held(self) -> None:
        """Send held commands whose service is ready; hold again those whose process is gone."""
        for req in self.pending.values():
            child = self.sup.children[req["target"]]
            if req["pid"] and (req["pid"] != child.pid or not child.alive):
                req["pid"] = 0                      # its process died before it answered: resend
            if not req["pid"] and child.ready:
                req["pid"] = child.pid
                send(self.control, req["cmd"])

    def reply(self, request: dict, body: dict | None = None, error: str | None = None) -> None:
        api.reply(self.api, request, body, error)

    # ---- the loop -----------------------------------------------------------------------------
    def serve(self) -> int:
        # the handlers first and the start inside the try: a Ctrl-C while the services start
        # stops them and removes the pool and the run file like one at any later time
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            self.write_run_file()
            for name in self.sup.children:
                if self.stopping:
                    break
                self.sup.start(name)
            self.write_run_file()
            log.info("run file %s (attach with `pcvr api status`)", self.run_dir / RUN_FILE)
            poller = zmq.Poller()
            for s in (self.api, self.inbox, self.render_sub, self.actions):
                poller.register(s, zmq.POLLIN)
            last_check = last_config = 0.0
            last_summary = time.monotonic()         # first summary after 10 s, once services have said something
            while not self.stopping:
                poller.poll(20)
                self._pump()
                now = time.monotonic()
                if now - last_check >= 0.25:
                    last_check = now
                    fatal = self.sup.check()
                    if fatal:
                        log.error("stopping: %s", "; ".join(self.sup.children[n].fatal for n in fatal))
                        self.exit_code = 3
                        self.stopping = True
                    self._send_held()
                    self._expire(now)
                if now - last_config >= 1.0:
                    last_config = now
                    self.publish_config()
                if now - last_summary >= 10.0:
                    last_summary = now
                    for n, c in self.sup.children.items():
                        log.info("%s: %s", n, c.state)
        finally:
            for s, h in old.items():
                signal.signal(s, h)
            self.shutdown()
        return self.exit_code

    def _on_signal(self, signum, _frame) -> None:
        if not self.stopping:
            log.info("%s: stopping every service", signal.Signals(signum).name)
        self.stopping = True

    def _pump(self) -> None:
        # every message is read through services.inbox.decoded and every handler is guarded: one
        # malformed message (a heartbeat without pid, a config action whose values are no object, a
        # screenshot reply with a cut image) is one warning line, never the end of the run
        bad = lambda e: log.warning("bad message from a service: %s", e)
        for env, msg in decoded(drain(self.inbox, on_error=bad), log):
            try:
                if isinstance(msg, M.Heartbeat):
                    first = not self.sup.children[msg.service].beats if msg.service in self.sup.children else False
                    self.sup.heartbeat(msg.service, msg.state, msg.counters, msg.pid)
                    if first and any(r["target"] == msg.service for r in self.pending.values()):
                        self._send_held()
                elif isinstance(msg, M.CommandReply):
                    req = self.pending.pop(env.id, None)
                    if req is not None:
                        self._finish(req, env)
            except Exception as exc:                # noqa: BLE001 - one bad message, one warning line
                log.warning("skipped a %r message from %s: %s: %s", env.type, env.sender or "?", type(exc).__name__, exc)
        for env, msg in decoded(drain(self.render_sub, on_error=bad), log):   # (a frame_stats without frame: skipped)
            if isinstance(msg, M.FrameStats):
                self.frames.append((time.monotonic(), env.body))
                self.frames_seen += 1
            elif isinstance(msg, M.Pose):
                self.last_pose = env.body
        for env, act in decoded(drain(self.actions, on_error=bad), log):
            try:
                if isinstance(act, M.Action) and act.name == "shutdown":
                    log.info("shutdown asked for by %s", act.args.get("source", "interaction"))
                    self.stopping = True
                elif isinstance(act, M.Action) and act.name == "set_config":
                    values = act.args.get("values", {})
                    if not isinstance(values, dict):
                        raise ValueError(f"'values' is {type(values).__name__}, not an object")
                    self.set_config(dict(values))
            except cfg.ConfigError as exc:
                log.warning("interaction asked for a bad config: %s", exc)
            except Exception as exc:                # noqa: BLE001
                log.warning("skipped a %r message from %s: %s: %s", env.type, env.sender or "?", type(exc).__name__, exc)
        while True:
            try:
                frames = self.api.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                break
            api.handle(self, frames)
        api.check_stats(self)

    def _finish(self, req: dict, env) -> None:
        """Answer an API request with its service's reply; a reply that cannot be turned into an
        answer (a cut screenshot, a result of the wrong kind) is an error reply, not a crash."""
        try:
            api.finish_command(self, req, env)
        except Exception as exc:                    # noqa: BLE001
            log.warning("bad %r reply from %s: %s: %s", env.type, env.sender or "?", type(exc).__name__, exc)
            self.reply(req, error=f"{req['target']} sent a reply that could not be read ({type(exc).__name__}: {exc}).")

    def _expire(self, now: float) -> None:
        for cid, req in list(self.pending.items()):
            if now > req["deadline"]:
                del self.pending[cid]
                child = self.sup.children[req["target"]]
                if not req["pid"] and not child.fatal:
                    self.reply(req, error=f"{req['target']} is restarting; try again.")
                elif child.fatal:
                    self.reply(req, error=f"{req['target']} is not running ({child.fatal}).")
                else:
                    self.reply(req, error=f"{req['target']} did not answer in time.")

    def shutdown(self) -> None:
        log.info("stopping")
        for _ in range(3):
            send_msg(self.control, M.Stop("*"), sender="launcher")
        self.sup.stop_all()
        self.pool.close()
        shm.unlink(self.pool_spec.name)
        gone = shm.unlink_prefix(self.prefix)
        left = shm.segments(self.prefix)
        log.info("removed shared memory %s%s", self.pool_spec.name,
                 f" and {len(gone)} other segment(s)" if gone else "")
        if left:
            log.error("segments left in /dev/shm: %s", ", ".join(left))
        self.ctx.destroy(linger=0)
        self._remove_socket_files()
        sock_dir = Path(next(iter(self.info.addresses.values()))[6:]).parent
        if sock_dir != self.run_dir and sock_dir.name == self.run_dir.name:
            shutil.rmtree(sock_dir, ignore_errors=True)
        rf = self.run_dir / RUN_FILE
        if rf.exists():
            os.replace(rf, self.run_dir / "run.stopped.json")
        log.info("stopped (log: %s)", self.run_dir / LOG_FILE)
        for h in logging.getLogger().handlers:
            h.flush()


def remove_run_dir(run_dir: str) -> None:
    shutil.rmtree(run_dir, ignore_errors=True)
