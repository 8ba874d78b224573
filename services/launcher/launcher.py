"""The launcher: sets a run up, supervises the services, serves the socket API, cleans up.

Set-up: a per-run directory (sockets, run file, config, log), the scene arrangement, and the
shared-memory pool, created *here* (not in the loader) so the launcher can always unlink it: on
Ctrl-C, SIGTERM, ``shutdown`` over the API, and after a ``kill -9`` of any child. It also unlinks
every other /dev/shm segment carrying the run's prefix, and on start the segments of earlier runs
whose launcher is gone.

Then one loop, never blocking for long: API requests (JSON over ROUTER, see :mod:`api`),
heartbeats and the replies to forwarded requests from the services, frame stats and poses from
render, config changes and shutdown requests from interaction; every 250 ms a supervision check (restart dead or hung services), every second the
full config on ``control`` (so a restarted service catches up), every 10 s one log line per service
saying what it is doing.
"""

from __future__ import annotations

import logging
import os
import signal
import time
from pathlib import Path

import zmq

from protocol import auth, exit_codes, shm
from protocol import config as cfg
from protocol import messages as M
from protocol.addresses import LOG_FILE, RUN_FILE, SERVICES, SHM_PREFIX, RunInfo, new_run_id, run_base
from protocol.storage import is_url
from services.launcher import api
from services.launcher.api_guard import ApiGuard
from services.launcher.command_relay import CommandRelay
from services.launcher.frame_log import FrameLog
from services.launcher.run_dir import (
    clean_stale_runs,
    close_logging,
    remove_run_dir,
    remove_socket_dir,
    remove_socket_files,
    run_addresses,
    setup_logging,
    write_config_file,
)
from services.launcher.scene import arrange, ensure_dataset, pool_spec
from services.launcher.supervisor import BACKGROUND_NICENESS, RENDER_NICENESS, Supervisor
from services.runtime.errors import UserError
from services.runtime.sizes import parse_size
from services.runtime.transport import receive, send

log = logging.getLogger("launcher")


class Launcher:
    """One run: created by ``__init__`` (nothing left behind if that fails), run by :meth:`serve`."""

    def __init__(
        self,
        datasets: list[str],
        *,
        hmd: str = "simulated",
        scale: float = 0.15,
        window: tuple[int, int] = (1280, 800),
        path: str | None = None,
        speed: float = 1.0,
        memory: str | int = "256M",
        transport: str = "ipc",
        api_endpoint: str | None = None,
        base: str | None = None,
        config: dict | None = None,
        hang_timeout: float = 5.0,
        console: bool = True,
        pipeline: str = "auto",
        command_timeout: float = 15.0,
        key_file: str | None = None,
        render_niceness: int = RENDER_NICENESS,
        fork_server: bool = True,
    ):
        if not -20 <= render_niceness <= 0:
            raise UserError(f"--render-niceness must be between -20 and 0, got {render_niceness}.")
        self.niceness = {n: BACKGROUND_NICENESS for n in SERVICES if n != "render"} | {"render": render_niceness}
        self.fork_server = fork_server
        self.datasets = [_absolute(ensure_dataset(d)) for d in datasets]  # fail before creating anything
        scene = arrange(self.datasets)
        key = self._read_key(key_file)
        self.base = Path(base) if base else run_base()
        try:
            self.base.mkdir(parents=True, exist_ok=True, mode=0o700)
            if not os.access(self.base, os.W_OK):
                raise PermissionError(13, "not writable")
        except OSError as exc:
            raise UserError(
                f"cannot hold run directories in {self.base} ({exc.strerror or exc}); choose another with --run-base."
            ) from None
        self.run_id = new_run_id()
        self.run_dir = self.base / self.run_id
        # every user mistake (endpoints, sizes) fails here, before a segment exists or a service starts
        addresses = run_addresses(self.run_dir, transport, api_endpoint)
        memory_bytes = parse_size(memory)
        self.run_dir.mkdir(parents=True, mode=0o700)
        os.chmod(self.run_dir, 0o700)  # the key, the log and the ipc sockets: this user's alone
        self._window = [int(window[0]), int(window[1])]
        try:
            self.guard = self._api_guard(key, key_file, addresses["api"])
            self._set_up(
                addresses, memory_bytes, scene, console, config, hmd, scale, path, speed, hang_timeout, pipeline
            )
        except BaseException:  # a user mistake, Ctrl-C or a bug half-way: nothing left behind
            self._abandon()
            raise
        self.frame_log = FrameLog()
        # an API request for render or interaction may wait this long (held + answer)
        self.relay = CommandRelay(self.sup, self.control, self.answer, float(command_timeout))
        self.waiting_stats: list[api.StatsWait] = []
        self.stopping = False
        self.stop_signal = ""  # SIGINT / SIGTERM that asked us to stop, logged once
        self.exit_code = exit_codes.OK
        self.started = time.monotonic()

    # ---- set-up -------------------------------------------------------------------------------
    @staticmethod
    def _read_key(key_file: str | None) -> bytes | None:
        if not key_file:
            return None
        try:
            return auth.read_key_file(key_file)
        except auth.AuthError as exc:
            raise UserError(str(exc)) from None

    def _api_guard(self, key: bytes | None, key_file: str | None, endpoint: str) -> ApiGuard:
        """The key every request must be signed with: the one given, or where the API can be
        reached from other hosts a new one in the run directory (0600); None otherwise."""
        if key is None and auth.requires_auth(endpoint):
            key_file = str(self.run_dir / auth.KEY_FILE)
            key = auth.new_key_file(key_file)
        return ApiGuard(key, os.path.abspath(key_file) if key is not None else "")

    def _set_up(
        self, addresses, memory_bytes, scene, console, config, hmd, scale, path, speed, hang_timeout, pipeline
    ) -> None:
        """Logging, config, run info, sockets, the pool, the supervisor: what :meth:`_abandon` undoes."""
        setup_logging(self.run_dir, console)
        clean_stale_runs(self.base)
        self.config = cfg.merged(cfg.defaults(), config or {})
        self.config_seq = 1
        # the launcher's pid in the name lets any later launcher remove it if this one is killed -9
        self.prefix = f"{SHM_PREFIX}{os.getpid()}_{self.run_id.replace('-', '')}_"
        self.pool_spec = pool_spec(self.datasets, self.prefix, memory_bytes)
        self.info = RunInfo(
            run_id=self.run_id,
            run_dir=str(self.run_dir),
            addresses=addresses,
            datasets=self.datasets,
            shm_prefix=self.prefix,
            pool=self.pool_spec.to_dict(),
            launcher_pid=os.getpid(),
            hmd=hmd,
            options={
                "scale": scale,
                "window": self._window,
                "path": path,
                "speed": speed,
                "memory": memory_bytes,
                "hang_timeout": hang_timeout,
                "pipeline": pipeline,
            },
            scene=scene,
            started=time.time(),
            key_file=self.guard.key_file,
        )
        self.write_config()
        self.ctx = zmq.Context.instance()
        try:
            self._sockets()
        except zmq.ZMQError as exc:
            self._abandon()
            raise UserError(
                f"cannot bind the {self._binding} socket at {addresses[self._binding]} ({str(exc.strerror).split(' (addr=')[0]})."
            ) from None
        try:
            self.pool = shm.Pool.create(self.pool_spec)  # reserves every page (no SIGBUS later)
        except shm.ShmError as exc:
            self._abandon()
            raise UserError(f"{str(exc).rstrip('.')}; use a smaller --memory.") from None
        if self.guard.required:
            log.warning(
                "the API at %s takes only requests signed with the key in %s (copy it to reach the run "
                "from another machine: pcvr api --endpoint ENDPOINT --key-file FILE)",
                addresses["api"],
                self.guard.key_file,
            )
        log.info(
            "run %s: %d dataset(s), pool %s = %d slots x %d KiB (%.0f MiB)",
            self.run_id,
            len(self.datasets),
            self.pool_spec.name,
            self.pool_spec.slots,
            self.pool_spec.slot_bytes // 1024,
            self.pool_spec.nbytes / 2**20,
        )
        self.sup = Supervisor(
            SERVICES,
            str(self.run_dir),
            str(self.run_dir / LOG_FILE),
            hang_timeout=hang_timeout,
            on_change=self.write_run_file,
            niceness=self.niceness,
            fork_server=self.fork_server,
        )

    def _abandon(self) -> None:
        """Undo what __init__ made before a start-up failure, however far it got: the pool, sockets,
        log file, run directory (a run directory without a run file is never swept later). Once."""
        if getattr(self, "_abandoned", False):
            return
        self._abandoned = True
        pool = getattr(self, "pool", None)
        if pool is not None:
            pool.close()
        if getattr(self, "pool_spec", None) is not None:
            shm.unlink(self.pool_spec.name)  # ours alone: the name carries our pid and run id
        if getattr(self, "ctx", None) is not None:
            self.ctx.destroy(linger=0)
        if getattr(self, "info", None) is not None:
            remove_socket_files(self.info.addresses)
            remove_socket_dir(self.info.addresses, self.run_dir)
        close_logging()
        remove_run_dir(str(self.run_dir))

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
        self.interaction_sub = sock(zmq.SUB, "interaction_pub", False, (M.ConfigChange.TYPE, M.ShutdownAsked.TYPE))

    def answer(self, request: api.ApiRequest, msg=None, error: str | None = None) -> None:
        api.answer(self.api, request, msg, error)

    def write_run_file(self) -> None:
        self.info.pids = (
            {"launcher": os.getpid(), **self.sup.pids()} if hasattr(self, "sup") else {"launcher": os.getpid()}
        )
        self.info.write()

    def write_config(self) -> None:
        write_config_file(self.run_dir, self.config)

    # ---- config -------------------------------------------------------------------------------
    def set_config(self, changes: dict) -> dict:
        """Validate and apply; raises ConfigError (nothing applied) on the first bad entry."""
        parsed = cfg.validate(changes)
        changed = {
            k: v
            for k, v in parsed.items()
            if not (self.config.get(k) == v or (v != v and self.config.get(k) != self.config.get(k)))
        }
        if changed:
            self.config.update(changed)
            self.config_seq += 1
            self.write_config()
            self.publish_config(list(changed))
            log.info("config: %s", ", ".join(f"{k}={v}" for k, v in changed.items()))
        return changed

    def publish_config(self, changed=()) -> None:
        send(self.control, M.Config(dict(self.config), self.config_seq, list(changed)), sender="launcher")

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
            for s in (self.api, self.inbox, self.render_sub, self.interaction_sub):
                poller.register(s, zmq.POLLIN)
            last_check = last_config = 0.0
            last_summary = time.monotonic()  # first summary after 10 s, once services have said something
            while not self.stopping:
                poller.poll(20)
                self._pump()
                now = time.monotonic()
                if now - last_check >= 0.25:
                    last_check = now
                    fatal = self.sup.check()
                    if fatal:
                        log.error("stopping: %s", "; ".join(self.sup.children[n].fatal for n in fatal))
                        self.exit_code = exit_codes.UNAVAILABLE
                        self.stopping = True
                    self.relay.send_held()
                    self.relay.expire(now)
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
            if self.stop_signal:
                log.info("%s: stopping every service", self.stop_signal)
            self.shutdown()
        return self.exit_code

    def _on_signal(self, signum, _frame) -> None:
        # no logging here: the signal may land inside a log write of the main flow, and the file
        # handler's buffer refuses a reentrant write (a "Logging error" traceback on stderr)
        if not self.stopping and not self.stop_signal:
            self.stop_signal = signal.Signals(signum).name
        self.stopping = True

    def _pump(self) -> None:
        # every message is read through services.runtime.transport.receive and every handler is
        # guarded: one malformed message (a heartbeat without pid, a config action whose values are no
        # object, a screenshot reply with a cut image) is one warning line, never the end of the run
        for env, msg in receive(self.inbox, log):
            try:
                if isinstance(msg, M.Heartbeat):
                    first = not self.sup.children[msg.service].beats if msg.service in self.sup.children else False
                    self.sup.heartbeat(msg.service, msg.state, msg.counters, msg.pid, msg.starting)
                    if first and self.relay.waits_for(msg.service):
                        self.relay.send_held()
                else:
                    self.relay.on_reply(env, msg)
            except Exception as exc:
                log.warning(
                    "skipped a %r message from %s: %s: %s", env.type, env.sender or "?", type(exc).__name__, exc
                )
        for _, msg in receive(self.render_sub, log):  # (a frame_stats without frame: skipped)
            if isinstance(msg, M.FrameStats):
                self.frame_log.add(msg)
            elif isinstance(msg, M.Pose):
                self.frame_log.last_pose = msg
        for env, msg in receive(self.interaction_sub, log):
            try:
                if isinstance(msg, M.ShutdownAsked):
                    log.info("shutdown asked for by %s", msg.source or "interaction")
                    self.stopping = True
                elif isinstance(msg, M.ConfigChange):
                    self.set_config(dict(msg.values))
            except cfg.ConfigError as exc:
                log.warning("interaction asked for a bad config: %s", exc)
            except Exception as exc:
                log.warning(
                    "skipped a %r message from %s: %s: %s", env.type, env.sender or "?", type(exc).__name__, exc
                )
        while True:
            try:
                frames = self.api.recv_multipart(zmq.NOBLOCK, copy=False)
            except zmq.Again:
                break
            api.handle(self, [f.bytes for f in frames], _peer_address(frames[-1]))
        api.check_stats(self)

    def shutdown(self) -> None:
        log.info("stopping")
        for _ in range(3):
            send(self.control, M.Stop("*"), sender="launcher")
        self.sup.stop_all()
        self.pool.close()
        shm.unlink(self.pool_spec.name)
        gone = shm.unlink_prefix(self.prefix)
        left = shm.segments(self.prefix)
        log.info(
            "removed shared memory %s%s", self.pool_spec.name, f" and {len(gone)} other segment(s)" if gone else ""
        )
        if left:
            log.error("segments left in /dev/shm: %s", ", ".join(left))
        self.ctx.destroy(linger=0)
        remove_socket_files(self.info.addresses)
        remove_socket_dir(self.info.addresses, self.run_dir)
        rf = self.run_dir / RUN_FILE
        if rf.exists():
            os.replace(rf, self.run_dir / "run.stopped.json")
        log.info("stopped (log: %s)", self.run_dir / LOG_FILE)
        for h in logging.getLogger().handlers:
            h.flush()


def _absolute(dataset: str) -> str:
    """A dataset path made absolute (the services run elsewhere); a URL as it is."""
    return dataset if is_url(dataset) else os.path.abspath(dataset)


def _peer_address(frame) -> str:
    """The remote address a message came from (tcp), "" where ZeroMQ knows none (ipc)."""
    try:
        return frame.get("Peer-Address") or ""
    except (zmq.ZMQError, AttributeError, TypeError):
        return ""
