"""The fork server: restarts of loader, lod and interaction forked from a process that already holds
their code, instead of a fresh interpreter.

Why: a restart from a fresh interpreter spends 1-4 CPU-seconds on imports (numpy, pyarrow, numba,
ZeroMQ) and on loading lod's kernels from numba's cache, on the cores render draws with, and lod
is gone for 2-3 s meanwhile (the soak's logs: 0.8-1.2 s until a loader or interaction runs,
1.4-1.7 s plus 0.7-1.2 s of kernels for lod). The server has imported every service module and
run lod's selection on a small dataset once (:func:`services.launcher.warm.warm_up_kernels`), so
a fork of it is running its service in about a tenth of a second, its kernels in memory.

How. The launcher starts ``python -m services.launcher.zygote RUN_DIR LOG`` once the run has
settled, at the background services' niceness; the server imports, warms, says ``ready`` on
stdout and then reads one JSON line per start on stdin (``{"service": "lod", "niceness": 5}``),
answering each with the new process's pid. A start is a double fork: the server's child sets the
niceness (inherited by everything the service starts), forks the service and exits at once, so the
service is orphaned to the launcher, which made itself a *child subreaper*
(``PR_SET_CHILD_SUBREAPER``). The launcher is then the service's parent as it is of a service it
exec'd: it waits for it and reads its exit status (:class:`Forked`), and the service's check that
its parent is the launcher holds (it waits until it has been adopted). The service runs in its own
session with stdin on /dev/null and stdout and stderr appended to the run's log, as
``python -m services.NAME.service --run-dir RUN_DIR`` would.

Forking a process with threads (OpenBLAS's, jemalloc's, Arrow's pools) is safe only where those
libraries reinitialise in the child; numpy's, pyarrow's and numba's do (200 forks after the
warm-up, each child selecting, computing with Arrow and numpy and opening ZeroMQ sockets: no hang,
0.18 s each). The server's own state is nothing but imports: it opens no socket and no dataset of
the run. Render is always exec'd: its GL and display libraries are its own. If the server is not
ready, has died or does not answer within ``answer_timeout``, the launcher execs the service as
before; a dead server is started again at the next check.
"""

from __future__ import annotations

import ctypes
import importlib
import json
import logging
import os
import select
import signal
import subprocess
import sys
import time
import traceback

log = logging.getLogger("launcher")

FORKED_SERVICES = ("loader", "lod", "interaction")
PR_SET_CHILD_SUBREAPER = 36
ADOPTION_WAIT_S = 2.0  # how long a forked service waits to become the launcher's child


def become_subreaper() -> bool:
    """Make this process adopt its orphaned descendants (Linux 3.4+); whether it could."""
    try:
        return ctypes.CDLL(None, use_errno=True).prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


class Forked:
    """A service the fork server started, this process's child by adoption: ``poll``, ``wait``,
    ``kill`` and ``returncode`` as :class:`subprocess.Popen` has them (a negative code: the signal)."""

    def __init__(self, pid: int):
        self.pid = pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped elsewhere, or never adopted: gone all the same
                self.returncode = -signal.SIGKILL
                return self.returncode
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout)
            time.sleep(0.005)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class Zygote:
    """The launcher's side of the fork server: start it, ask it for a service, know whether it is
    there to ask."""

    def __init__(self, run_dir: str, log_path: str, niceness: int, answer_timeout: float = 1.0):
        self.run_dir, self.log_path, self.niceness = run_dir, log_path, niceness
        self.answer_timeout = answer_timeout
        self.proc: subprocess.Popen | None = None
        self.ready = False
        self.started = 0.0

    def start(self) -> None:
        with open(self.log_path, "ab", buffering=0) as logf:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "services.launcher.zygote", self.run_dir, self.log_path, str(os.getpid())],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=logf,
                start_new_session=True,
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
            )
        try:
            os.setpriority(os.PRIO_PROCESS, self.proc.pid, self.niceness)
        except OSError:
            pass
        self.ready, self.started = False, time.monotonic()
        log.info(
            "started the fork server (pid %d): restarts of %s will fork from it",
            self.proc.pid,
            ", ".join(FORKED_SERVICES),
        )

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def poll_ready(self) -> bool:
        """Whether it has said ``ready`` (read without blocking)."""
        if not self.ready and self.alive and _readable(self.proc.stdout, 0.0):
            line = self.proc.stdout.readline()
            if line.strip() == b"ready":
                self.ready = True
                log.info("fork server ready (pid %d, %.1f s)", self.proc.pid, time.monotonic() - self.started)
        return self.ready and self.alive

    def spawn(self, service: str, niceness: int) -> Forked | None:
        """The new process of ``service``, or None where the server cannot start it now."""
        if service not in FORKED_SERVICES or not self.poll_ready():
            return None
        try:
            self.proc.stdin.write(json.dumps({"service": service, "niceness": niceness}).encode() + b"\n")
            self.proc.stdin.flush()
            if not _readable(self.proc.stdout, self.answer_timeout):
                raise TimeoutError(f"no answer in {self.answer_timeout:.1f} s")
            pid = int(json.loads(self.proc.stdout.readline())["pid"])
        except (OSError, ValueError, KeyError, TimeoutError) as exc:
            log.warning(
                "fork server (pid %d) failed to start %s (%s); starting it from a fresh interpreter",
                self.proc.pid,
                service,
                exc,
            )
            self.stop()
            return None
        return Forked(pid)

    def stop(self) -> None:
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.kill()
            self.proc.wait()
            for f in (self.proc.stdin, self.proc.stdout):
                try:
                    f.close()
                except OSError:
                    pass
        self.proc, self.ready = None, False


def _readable(f, timeout: float) -> bool:
    return bool(select.select([f], [], [], timeout)[0])


# ---- the server's side ----------------------------------------------------------------------


def _service_class(name: str):
    from services.runtime.service import Service

    module = importlib.import_module(f"services.{name}.service")
    return next(v for v in vars(module).values() if isinstance(v, type) and issubclass(v, Service) and v.name == name)


def _run_service(name: str, run_dir: str, log_path: str, launcher_pid: int) -> None:
    """In the forked service: become what an exec'd one is, run it, never return."""
    code = 1
    try:
        os.setsid()
        out = os.open(log_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(out, 1)
        os.dup2(out, 2)
        os.close(out)
        os.close(null)
        deadline = time.monotonic() + ADOPTION_WAIT_S
        while os.getppid() != launcher_pid:
            if time.monotonic() > deadline:
                print(f"{name}: forked, but the launcher (pid {launcher_pid}) did not adopt it", file=sys.stderr)
                os._exit(1)
            time.sleep(0.001)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        from services.runtime.service import service_main

        code = service_main(_service_class(name), ["--run-dir", run_dir])
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException:
        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def _spawn(name: str, niceness: int, run_dir: str, log_path: str, launcher_pid: int) -> int:
    r, w = os.pipe()
    middle = os.fork()
    if middle == 0:
        try:
            os.close(r)
            try:
                if os.getpriority(os.PRIO_PROCESS, 0) != niceness:
                    os.setpriority(os.PRIO_PROCESS, 0, niceness)  # inherited by the service and its threads
            except OSError:  # a priority above the server's: the launcher's check reports what it got
                pass
            pid = os.fork()
            if pid == 0:
                os.close(w)
                _run_service(name, run_dir, log_path, launcher_pid)
            os.write(w, str(pid).encode())
        finally:
            os._exit(0)
    os.close(w)
    with os.fdopen(r, "rb") as f:
        data = f.read()
    os.waitpid(middle, 0)  # once it has exited its child is the launcher's: then the pid is answered
    return int(data)


def main(argv: list[str]) -> int:
    run_dir, log_path, launcher_pid = argv[0], argv[1], int(argv[2])
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the launcher's; it stops this server
    for name in FORKED_SERVICES:
        importlib.import_module(f"services.{name}.service")
    from services.launcher.warm import warm_up_kernels

    warm_up_kernels()
    sys.stdout.buffer.write(b"ready\n")
    sys.stdout.flush()
    for line in sys.stdin.buffer:  # ends when the launcher closes the pipe (or is gone)
        req = json.loads(line)
        if req.get("service") not in FORKED_SERVICES:
            return 2
        pid = _spawn(str(req["service"]), int(req["niceness"]), run_dir, log_path, launcher_pid)
        sys.stdout.buffer.write(json.dumps({"pid": pid}).encode() + b"\n")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
