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
from pathlib import Path

import zmq

from protocol import exit_codes
from protocol import config as cfg
from protocol import messages as M
from protocol.addresses import CONFIG_FILE, RunInfo
from services.runtime.transport import drain, send_msg
from services.runtime.inbox import decoded

HEARTBEAT_S = 0.5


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
            values.update(cfg.validate({k: v for k, v in raw.items() if k in cfg.BY_NAME}))
        except (ValueError, cfg.ConfigError):
            pass
    return values


class Service:
    """Base of a service process; subclasses call :meth:`poll_control` and :meth:`beat` often."""

    name = "service"

    def __init__(self, run_dir: str):
        self.run_dir = run_dir
        self.info = RunInfo.read(run_dir)
        self.log = logging.getLogger(self.name)
        self.zctx = zmq.Context.instance()
        self.config = read_config(run_dir)
        self.config_seq = -1
        self.stopping = False
        self._last_beat = 0.0
        self._ppid = self.info.launcher_pid or os.getppid()   # not getppid(): the launcher may already be gone
        self.control = self.zctx.socket(zmq.SUB)
        self.control.setsockopt(zmq.LINGER, 0)
        for t in (M.Config.TYPE, M.Command.TYPE, M.Stop.TYPE):
            self.control.setsockopt(zmq.SUBSCRIBE, t.encode())
        self.control.connect(self.info.addresses["control"])
        self.to_launcher = self.socket(zmq.PUSH, connect="launcher_in", hwm=1000)
        signal.signal(signal.SIGTERM, self._on_term)
        signal.signal(signal.SIGINT, signal.SIG_IGN)   # Ctrl-C goes to the launcher, which stops us

    def _on_term(self, *_):
        self.stopping = True

    def socket(self, kind: int, *, bind: str | None = None, connect: str | None = None,
               subscribe: tuple[str, ...] = (), hwm: int = 100) -> zmq.Socket:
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
        return send_msg(sock, msg, sender=self.name, id=id)

    def beat(self, state: str = "", counters: dict | None = None, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self._last_beat >= HEARTBEAT_S:
            self._last_beat = now
            if os.getppid() != self._ppid:
                self.log.warning("launcher is gone: stopping")
                self.stopping = True
            self.send(self.to_launcher, M.Heartbeat(self.name, os.getpid(), state, counters or {}))

    def poll_control(self) -> list:
        """Apply config and stop messages; return commands addressed to this service."""
        commands = []
        envs = drain(self.control, on_error=lambda e: self.log.warning("bad control message: %s", e))
        for env, msg in decoded(envs, self.log):
            if isinstance(msg, M.Config):
                if msg.seq != self.config_seq:
                    old = self.config
                    try:
                        new = dict(self.config)
                        new.update(cfg.validate({k: v for k, v in msg.values.items() if k in cfg.BY_NAME}))
                    except cfg.ConfigError as exc:
                        self.log.warning("ignored config: %s", exc)
                        continue
                    self.config, self.config_seq = new, msg.seq
                    changed = [k for k in new if not _same(old.get(k), new[k])]
                    if changed:
                        self.on_config(changed)
            elif isinstance(msg, M.Stop):
                if msg.target in ("*", self.name) and not self.stopping:
                    self.log.info("stop requested")
                    self.stopping = True
            elif isinstance(msg, M.Command) and msg.target == self.name:
                commands.append((env, msg))
        return commands

    def reply(self, env, name: str, result: dict | None = None, error: str | None = None) -> None:
        from protocol.envelope import STATUS_ERROR, STATUS_OK, make
        out = make(M.CommandReply.TYPE, {"name": name, "result": result or {}}, sender=self.name,
                   id=env.id, status=STATUS_ERROR if error else STATUS_OK, error=error)
        from services.runtime.transport import send
        send(self.to_launcher, out)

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
