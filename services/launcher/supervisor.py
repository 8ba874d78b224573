"""Child processes: start each service, notice when one dies or hangs, restart it, stop them all.

Each service is ``python -m services.<name>.service --run-dir DIR`` in its own session (so a
Ctrl-C in the terminal reaches only the launcher, which then stops the children in order), with
stdout and stderr appended to the run's log. A service is *dead* when its process has exited and
*hung* when it has sent no heartbeat for ``hang_timeout`` seconds (it is then killed with SIGKILL
and restarted like a dead one). Restarts back off when a service keeps dying, and stop after
``max_restarts`` within a minute; a service that exits with the no-HMD code is not restarted.

Each service may run at another CPU priority than the launcher (``niceness``, added to the
launcher's own). Render's frame loop is the one that must never wait, as a VR runtime's compositor:
it asks for a *higher* priority (a negative niceness, which needs ``CAP_SYS_NICE`` or an
``RLIMIT_NICE`` that allows it, as SteamVR's compositor does), and gets the highest the user may
set, with one warning where that is less than it asked. The others run nicer (no privilege
needed): on a machine whose cores render's rasterizer fills, a restarted lod or loader (its
imports, its kernels from numba's cache) or a busy API client otherwise takes its share of them
from render's frames. They are not starved: they take what render leaves, and render waits on the
display between frames.

Restarts wait for each other: a service is not restarted while another is still starting (its
process runs but has not yet sent a heartbeat that says its start-up is over; lod loads its
kernels beside its loop), for ``startup_hold`` seconds at most. A start-up from a fresh
interpreter costs 1-4 CPU-s (imports, numba's cache), and in the fault soak the windows where two
overlapped were the ones over two frames (bench/RESULTS.md, "soak"). A dead service costs render
nothing while it waits: render draws what it holds. Render itself is never held (``unheld``): its
start-up is the frame loop's.

With ``fork_server``, restarts of loader, lod and interaction fork from a process that holds their
code (:mod:`services.launcher.zygote`; 0.05-0.25 CPU-s each), started once every service has
settled; until it is ready, or after it died, they start from a fresh interpreter as the first
starts do.
"""

from __future__ import annotations

import logging
import os
import resource
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field

from protocol import exit_codes
from services.launcher.zygote import Zygote, become_subreaper

log = logging.getLogger("launcher")

EXIT_FATAL = (exit_codes.UNAVAILABLE,)  # restarting cannot bring a headset

# every service but render runs this much nicer than the launcher: at +5 a process gets about a
# third of the CPU share of one at the launcher's priority when both want a core
BACKGROUND_NICENESS = 5
# and render asks for this much less, where the user may set it (``pcvr run --render-niceness``):
# at -10 it gets about nine times the share of an API client at 0, and 28 times that of a service
RENDER_NICENESS = -10
# the longest a start-up holds another service's restart: a start-up past it (lod compiling its
# kernels after an install, ~20 s) is not typical of one, and a dead service must come back
STARTUP_HOLD_S = 8.0


@dataclass
class Child:
    name: str
    proc: subprocess.Popen | None = None
    started: float = 0.0
    last_beat: float = 0.0
    state: str = "starting"
    counters: dict = field(default_factory=dict)
    restarts: int = 0
    restart_times: list = field(default_factory=list)
    next_start: float = 0.0
    fatal: str | None = None
    beats: int = 0  # heartbeats from the current process (0: starting, not ready)
    killing: bool = False  # SIGKILLed, not exited yet (stuck in the kernel): check() picks it up
    niceness: int | None = None  # of its current process, as set at its start
    starting: bool = True  # its latest heartbeat said start-up work still runs (or none came yet)
    forked: bool = False  # its current process came from the fork server
    held_by: str | None = None  # its restart waits for this service's start-up

    @property
    def ready(self) -> bool:
        """Its current process runs and has sent a heartbeat: it listens on ``control``."""
        return self.alive and self.beats > 0

    @property
    def settled(self) -> bool:
        """Ready, and its start-up is over: it no longer takes the CPU a start-up takes."""
        return self.ready and not self.starting

    @property
    def pid(self) -> int:
        return self.proc.pid if self.proc else 0

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None


class Supervisor:
    def __init__(
        self,
        names,
        run_dir: str,
        log_path: str,
        *,
        hang_timeout: float = 5.0,
        startup_grace: float = 20.0,
        max_restarts: int = 10,
        on_change=None,
        kill_wait: float = 1.0,
        niceness: dict[str, int] | None = None,
        startup_hold: float = STARTUP_HOLD_S,
        unheld: tuple[str, ...] = ("render",),
        fork_server: bool = False,
    ):
        self.children = {n: Child(n) for n in names}
        self.run_dir = run_dir
        self.log_path = log_path
        self.hang_timeout = hang_timeout
        self.startup_grace = startup_grace
        self.max_restarts = max_restarts
        self.kill_wait = kill_wait  # seconds check() waits for a SIGKILLed child at most
        self.on_change = on_change or (lambda: None)
        self.niceness = dict(niceness or {})  # service -> niceness above the launcher's (0: the same)
        self._denied: set[str] = set()  # services told once that they run at less than the priority asked
        self.startup_hold = startup_hold
        self.unheld = frozenset(unheld)
        self._logf = open(log_path, "ab", buffering=0)
        self.zygote = Zygote(run_dir, log_path, self._wanted_niceness(BACKGROUND_NICENESS)) if fork_server else None
        self._zygote_next = 0.0  # when a dead fork server may be started again

    def start(self, name: str) -> None:
        c = self.children[name]
        forked = self.zygote.spawn(name, self._wanted_niceness(self.niceness.get(name, 0))) if self.zygote else None
        if forked is not None:
            c.proc = forked
        else:
            env = dict(os.environ)
            env["PYTHONUNBUFFERED"] = "1"
            c.proc = subprocess.Popen(
                [sys.executable, "-m", f"services.{name}.service", "--run-dir", self.run_dir],
                stdout=self._logf,
                stderr=self._logf,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
                env=env,
            )
        c.forked = forked is not None
        self._set_priority(c)
        # nothing of the previous process carries over: no counters, no heartbeat yet
        c.started = c.last_beat = time.monotonic()
        c.state, c.counters, c.beats, c.killing = "starting", {}, 0, False
        c.starting, c.held_by = True, None
        log.info("started %s (pid %d, niceness %s%s)", name, c.pid, c.niceness, ", forked" if c.forked else "")
        self.on_change()

    def _set_priority(self, c: Child) -> None:
        """Set ``c``'s niceness from here right after the exec: the child is one thread then (Linux
        keeps a niceness per thread, and the threads it starts later, numba's, ZeroMQ's and
        llvmpipe's, inherit it), and no code runs between fork and exec. A priority above the
        launcher's that this user may not set becomes the highest one it may (``RLIMIT_NICE``)."""
        c.niceness = None
        own = os.getpriority(os.PRIO_PROCESS, 0)
        want = self._wanted_niceness(self.niceness.get(c.name, 0))
        try:
            if want != own:
                try:
                    os.setpriority(os.PRIO_PROCESS, c.pid, want)
                except PermissionError:
                    allowed = allowed_niceness(want, own, resource.getrlimit(resource.RLIMIT_NICE)[0])
                    if allowed != own:
                        os.setpriority(os.PRIO_PROCESS, c.pid, allowed)
            c.niceness = os.getpriority(os.PRIO_PROCESS, c.pid)
        except OSError as exc:  # gone already: its exit is picked up by check()
            log.warning("could not set %s's CPU priority (pid %d): %s", c.name, c.pid, exc)
            return
        if c.niceness > want and c.name not in self._denied:
            self._denied.add(c.name)
            log.warning(
                "%s runs at niceness %d, not the %d asked for: a higher CPU priority needs CAP_SYS_NICE or an "
                "RLIMIT_NICE of %d (README, 'CPU priority'); other processes may then delay its frames",
                c.name,
                c.niceness,
                want,
                20 - want,
            )

    @staticmethod
    def _wanted_niceness(above: int) -> int:
        """The niceness ``above`` the launcher's, within what Linux has."""
        return max(-20, min(19, os.getpriority(os.PRIO_PROCESS, 0) + above))

    def _keep_fork_server(self, now: float) -> None:
        """Start the fork server once every service has settled (its own start-up is one more), and
        again, at most every 10 s, after it died."""
        z = self.zygote
        if z.alive:
            z.poll_ready()
            return
        if now < self._zygote_next or not all(c.settled for c in self.children.values()):
            return
        if z.proc is not None:
            log.warning("the fork server (pid %d) exited (%s); starting it again", z.proc.pid, _describe(z.proc.poll()))
            z.stop()
        elif not become_subreaper():  # first start: from now on this process adopts what its children orphan
            log.warning("this kernel cannot make the launcher a child subreaper: restarts start fresh interpreters")
            self.zygote = None
            return
        z.start()
        self._zygote_next = now + 10.0

    def start_all(self) -> None:
        for n in self.children:
            self.start(n)

    def heartbeat(self, name: str, state: str, counters: dict, pid: int, starting: bool = False) -> None:
        c = self.children.get(name)
        if c is None or pid != c.pid:
            return
        c.last_beat = time.monotonic()
        c.beats += 1
        c.state, c.counters, c.starting = state, counters, bool(starting)

    def _starting_other(self, c: Child, now: float) -> str | None:
        """The service whose start-up ``c``'s restart waits for, if any."""
        if c.name in self.unheld:
            return None
        for o in self.children.values():
            if o is not c and o.alive and not o.settled and now - o.started < self.startup_hold:
                return o.name
        return None

    def check(self) -> list[str]:
        """Restart dead or hung services; returns the names of fatally failed ones."""
        now = time.monotonic()
        fatal = []
        if self.zygote is not None:
            self._keep_fork_server(now)
        for c in self.children.values():
            if c.fatal:
                fatal.append(c.name)
                continue
            if c.proc is None:
                if now < c.next_start:
                    continue
                other = self._starting_other(c, now)
                if other is None:
                    self.start(c.name)
                elif c.held_by != other:
                    c.held_by, c.state = other, f"waiting for {other} to finish starting"
                    log.info("%s restarts once %s has started (one start-up at a time)", c.name, other)
                    self.on_change()
                continue
            code = c.proc.poll()
            if code is None and c.killing:
                self._kill(c)  # still there: stuck in the kernel; look again next check
                continue
            if code is None:
                grace = self.startup_grace if c.beats == 0 else self.hang_timeout
                if now - c.last_beat > grace:
                    log.warning(
                        "%s (pid %d) sent no heartbeat for %.1f s: hung, killing it", c.name, c.pid, now - c.last_beat
                    )
                    self._kill(c)
                    try:
                        # bounded: a process in an uninterruptible call dies only when the call returns,
                        # and the launcher must go on serving meanwhile
                        code = c.proc.wait(timeout=self.kill_wait)
                    except subprocess.TimeoutExpired:
                        log.warning(
                            "%s (pid %d) has not exited %.1f s after SIGKILL; waiting for it",
                            c.name,
                            c.pid,
                            self.kill_wait,
                        )
                        c.killing, c.state = True, "killing"
                        continue
                else:
                    continue
            c.killing = False
            if code in EXIT_FATAL:
                c.fatal = f"{c.name} exited with code {code}"
                log.error("%s cannot run here (exit %d); see the log above", c.name, code)
                fatal.append(c.name)
                continue
            c.restart_times = [t for t in c.restart_times if now - t < 60] + [now]
            if len(c.restart_times) > self.max_restarts:
                c.fatal = f"{c.name} died {len(c.restart_times)} times within a minute"
                log.error("%s keeps dying; giving up", c.name)
                fatal.append(c.name)
                continue
            delay = min(5.0, 0.25 * 2 ** max(0, len(c.restart_times) - 2))
            c.restarts += 1
            log.warning(
                "%s (pid %d) died (exit %s); restart #%d in %.2f s",
                c.name,
                c.proc.pid,
                _describe(code),
                c.restarts,
                delay,
            )
            c.proc, c.next_start, c.state = None, now + delay, "restarting"
            c.counters, c.beats, c.held_by = {}, 0, None
        return fatal

    def _kill(self, c: Child, sig=signal.SIGKILL) -> None:
        try:
            os.kill(c.proc.pid, sig)
        except ProcessLookupError:
            pass

    def stop_all(self, timeout: float = 4.0) -> None:
        """The children were asked to stop over ``control``; TERM, then KILL whoever is left."""
        if self.zygote is not None:
            self.zygote.stop()
        deadline = time.monotonic() + timeout / 2
        for phase in (None, signal.SIGTERM, signal.SIGKILL):
            if phase is not None:
                for c in self.children.values():
                    if c.alive:
                        log.info("stopping %s with %s", c.name, signal.Signals(phase).name)
                        self._kill(c, phase)
                deadline = time.monotonic() + timeout / 2
            while time.monotonic() < deadline and any(c.alive for c in self.children.values()):
                time.sleep(0.02)
            if not any(c.alive for c in self.children.values()):
                break
        for c in self.children.values():
            if c.proc is not None:
                try:
                    c.proc.wait(timeout=1)
                except subprocess.TimeoutExpired:
                    pass
        self._logf.close()

    def pids(self) -> dict[str, int]:
        return {n: c.pid for n, c in self.children.items() if c.proc is not None}

    def status(self) -> dict:
        now = time.monotonic()
        out = {}
        for n, c in self.children.items():
            alive = c.alive
            # a process that died since the last check() shows nothing of itself any more
            gone = not alive and not c.fatal
            out[n] = {
                "pid": c.pid,
                "alive": alive,
                "ready": alive and c.beats > 0,
                "state": "restarting" if gone and c.proc is not None else c.state,
                "restarts": c.restarts,
                "heartbeat_age_s": round(now - c.last_beat, 3) if alive and c.beats else None,
                "started_s": round(now - c.started, 3) if c.proc else None,
                "niceness": c.niceness if c.proc else None,
                "forked": c.forked if c.proc else None,
                "counters": {} if gone else c.counters,
                "fatal": c.fatal,
            }
        return out


def allowed_niceness(want: int, own: int, rlimit_nice: int) -> int:
    """The niceness nearest ``want`` that a process at ``own`` may set without CAP_SYS_NICE: any
    higher one, and a lower one down to ``20 - rlimit_nice`` (``RLIMIT_NICE``'s soft limit)."""
    return want if want >= own else min(own, max(want, 20 - rlimit_nice))


def stop_launcher(proc: subprocess.Popen, grace: float = 20.0) -> None:
    """Stop a ``pcvr run`` started by a tool (demo, benchmarks) in its own session: SIGTERM so it
    stops its services and removes its segments, and SIGKILL to the whole group after ``grace`` s."""
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=grace)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def _describe(code: int) -> str:
    if code is not None and code < 0:
        try:
            return f"signal {signal.Signals(-code).name}"
        except ValueError:
            return str(code)
    return str(code)
