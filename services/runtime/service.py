"""What every pcvr service process shares: run file, logging, control socket, heartbeats.

A service is started as ``python -m services.<name>.service --run-dir DIR``. It reads the run
file (addresses, datasets, pool), the current config (``config.json``, so a restarted service
starts where the others are), subscribes to the launcher's ``control`` socket for config updates,
commands and stop, and pushes a heartbeat with a one-line state to ``launcher_in`` at least every
``HEARTBEAT_S``. The launcher treats a silent service as hung and restarts it.

Logging goes to stderr, which the launcher points at the run's log: one line per noteworthy
action, prefixed with the service name.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path

import zmq

from protocol import codec, exit_codes
from protocol import config as cfg
from protocol import messages as M
from protocol.addresses import CONFIG_FILE, RunInfo
from services.runtime.transport import receive, send, send_envelope

HEARTBEAT_S = 0.5
#: what a request handler raises for the caller's mistake (numpy's LinAlgError is a ValueError)
CALLER_ERRORS = (ValueError, TypeError, KeyError, IndexError)


def setup_logging(name: str, level: int = logging.INFO) -> logging.Logger:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(asctime)s.%(msecs)03d %(name)-11s %(message)s", "%H:%M:%S"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)
    return logging.getLogger(name)


def read_config(run_dir: str | os.PathLike) -> dict:
    values = cfg.defaults()
    p = Path(run_dir) / CONFIG_FILE
    if p.is_file():
        try:
            raw = json.loads(p.read_text())
            values.update(cfg.validate_known(raw))
        except (ValueError, cfg.ConfigError):
            pass
    return values


class Service:
    """Base of a service process; subclasses call :meth:`poll_control` and :meth:`beat` often."""

    name = "service"

    @property
    def starting(self) -> bool:
        """Whether start-up work still runs beside the loop (heartbeats already flow): the launcher
        holds the restart of another service until it is over (one start-up at a time)."""
        return False

    def __init__(self, run_dir: str):
        self.run_dir = run_dir
        self.info = RunInfo.read(run_dir)
        self.log = logging.getLogger(self.name)
        self.zctx = zmq.Context.instance()
        self.config = read_config(run_dir)
        self.config_seq = -1
        self.stopping = False
        self.handlers: dict[type, Callable] = {}
        self._last_beat = 0.0
        self._ppid = self.info.launcher_pid or os.getppid()  # not getppid(): the launcher may already be gone
        self.control = self.zctx.socket(zmq.SUB)
        self.control.setsockopt(zmq.LINGER, 0)
        for t in (M.Config.TYPE, M.Stop.TYPE):
            self.control.setsockopt(zmq.SUBSCRIBE, t.encode())
        self.control.connect(self.info.addresses["control"])
        self.to_launcher = self.socket(zmq.PUSH, connect="launcher_in", hwm=1000)
        signal.signal(signal.SIGTERM, self._on_term)
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the launcher, which stops us

    def _on_term(self, *_):
        self.stopping = True

    def socket(
        self,
        kind: int,
        *,
        bind: str | None = None,
        connect: str | None = None,
        subscribe: tuple[str, ...] = (),
        hwm: int = 100,
    ) -> zmq.Socket:
        s = self.zctx.socket(kind)
        s.setsockopt(zmq.LINGER, 0)
        s.setsockopt(zmq.SNDHWM, hwm)
        s.setsockopt(zmq.RCVHWM, hwm)
        for t in subscribe:
            s.setsockopt(zmq.SUBSCRIBE, t.encode())
        if bind:
            s.bind(self.info.addresses[bind])
        if connect:
            s.connect(self.info.addresses[connect])
        return s

    def send(self, sock: zmq.Socket, msg, id: str = "") -> bool:
        return send(sock, msg, sender=self.name, id=id)

    def beat(self, report: Callable[[], tuple[str, dict]], force: bool = False) -> None:
        """Send ``report()`` (the state line and the counters) if a heartbeat is due. A callable,
        called only then: the loops call this every iteration, and render's counters alone took
        3-4 ms to build on the two-core machine, a sixth of its frame when built every frame."""
        now = time.monotonic()
        if force or now - self._last_beat >= HEARTBEAT_S:
            self._last_beat = now
            if os.getppid() != self._ppid:
                self.log.warning("launcher is gone: stopping")
                self.stopping = True
            state, counters = report()
            self.send(self.to_launcher, M.Heartbeat(self.name, os.getpid(), state, counters, self.starting))

    def answer_requests(self, handlers: dict[type, Callable]) -> None:
        """Answer these API request types (of :mod:`protocol.api`), which the launcher forwards on
        ``control``: each handler takes the request and returns its typed reply."""
        self.handlers = dict(handlers)
        for cls in handlers:
            self.control.setsockopt(zmq.SUBSCRIBE, cls.TYPE.encode())

    def poll_control(self) -> list:
        """Apply config and stop messages and answer the requests of :meth:`answer_requests`;
        return the other messages on ``control`` as ``(envelope, message)`` (interaction: the
        relayed input events)."""
        others = []
        for env, msg in receive(self.control, self.log):
            if isinstance(msg, M.Config):
                self.apply_config(env, msg)
            elif isinstance(msg, M.Stop):
                if msg.target in ("*", self.name) and not self.stopping:
                    self.log.info("stop requested")
                    self.stopping = True
            elif type(msg) in self.handlers:
                self.answer(env, msg)
            else:
                others.append((env, msg))
        return others

    def answer(self, env, request) -> None:
        """Reply to ``request`` on ``launcher_in``. A failure is the caller's (a bad argument, a
        headset that takes no pose): one sentence in the error reply, and the loop goes on; a bug
        of ours is logged with its traceback and answered too."""
        reply, error = None, None
        try:
            reply = self.handlers[type(request)](request)
        except CALLER_ERRORS as exc:
            error = str(exc) or exc.__class__.__name__
        except Exception as exc:
            self.log.exception("%r failed", request.TYPE)
            error = f"{self.name} could not answer {request.TYPE!r} ({exc.__class__.__name__}: {exc})."
        send_envelope(self.to_launcher, codec.reply(env, reply, sender=self.name, error=error))

    def apply_config(self, env, msg: M.Config) -> None:
        """Take a config snapshot unless it is the one already applied (the launcher repeats it
        every second); :meth:`on_config` hears of the keys whose value changed."""
        if msg.seq == self.config_seq:
            return
        try:
            new = {**self.config, **cfg.validate_known(msg.values)}
        except cfg.ConfigError as exc:
            self.log.warning("ignored a config from %s: %s", env.sender or "?", exc)
            return
        old, self.config, self.config_seq = self.config, new, msg.seq
        changed = [k for k in new if not _same(old.get(k), new[k])]
        if changed:
            self.on_config(changed)

    def on_config(self, changed: list[str]) -> None:
        """Hook: keys whose value changed."""

    def close(self) -> None:
        self.zctx.destroy(linger=0)


def _same(a, b) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b)


def service_main(cls, argv=None) -> int:
    p = argparse.ArgumentParser(prog=f"python -m services.{cls.name}.service")
    p.add_argument("--run-dir", required=True)
    args = p.parse_args(argv)
    log = setup_logging(cls.name)
    svc = None
    try:
        svc = cls(args.run_dir)
        svc.log.info("started, pid %d", os.getpid())
        svc.run()
        svc.log.info("stopped")
        return exit_codes.OK
    except Exception as exc:
        code = getattr(exc, "exit_code", None)
        if code:
            log.error("%s", exc)
            return int(code)
        log.exception("crashed")
        return exit_codes.FAILED
    finally:
        if svc is not None:
            svc.close()
