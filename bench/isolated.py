"""A reusable child process for fuzz cases whose code under test can kill its interpreter.

Why: pye57 is a C++ extension (libE57Format); a malformed file that makes it dereference garbage
ends the Python process with a signal, which ``bench.fuzz.pcvr``'s in-process bound cannot turn
into a Defect (it would end the fuzzer). Each case is a call ``module.function(*args)`` run in a
child (``multiprocessing`` spawn: no fork of the parent's threads), returning its outcome string;
the child stays up for the next case, so the interpreter and numba's kernels load once, not per
case. A child that dies is a ``crash`` Defect naming the signal, one that does not answer within
the bound is a ``hang`` (killed); either way the next case gets a fresh child. A Defect raised in
the child comes back as the same Defect.
"""

from __future__ import annotations

import importlib
import multiprocessing
import signal
from multiprocessing.connection import Connection

from bench.fuzz import Defect


def _serve(conn: Connection, warm: bool) -> None:
    """The child's loop: ``(module, function, args)`` in, ``("ok", outcome)`` or ``("defect",
    (kind, detail, where))`` out, until the pipe closes. ``warm``: the build's kernels are loaded
    first, before any case's time bound starts."""
    if warm:
        from services.loader.build import kernels

        kernels.warm_up()
    conn.send(("ready", ""))
    while True:
        try:
            module, function, args = conn.recv()
        except EOFError:
            return
        try:
            outcome = getattr(importlib.import_module(module), function)(*args)
            conn.send(("ok", outcome))
        except Defect as d:
            conn.send(("defect", (d.kind, d.detail, d.where)))
        except Exception as exc:  # the check itself failed: the harness's fault, reported as such
            conn.send(("defect", ("harness", f"{type(exc).__name__}: {exc}", f"{module}.{function}")))


class Child:
    """One child process serving calls; restarted after a crash or a hang."""

    def __init__(self, warm: bool = True, start_timeout_s: float = 120.0):
        self.warm, self.start_timeout_s = warm, start_timeout_s
        self.proc = None
        self.conn: Connection | None = None
        self.started = 0  # children started (1 + crashes and hangs)

    def _start(self) -> None:
        ctx = multiprocessing.get_context("spawn")
        parent, child = ctx.Pipe()
        self.proc = ctx.Process(target=_serve, args=(child, self.warm), daemon=True, name="pcvr-fuzz-child")
        self.proc.start()
        child.close()
        self.conn = parent
        self.started += 1
        if not parent.poll(self.start_timeout_s):
            self.close()
            raise RuntimeError(f"the fuzz child did not start within {self.start_timeout_s:g} s")
        parent.recv()

    def call(self, module: str, function: str, args: tuple, timeout_s: float) -> str:
        """``module.function(*args)`` in the child: its outcome, or a Defect (its own, a crash, a hang)."""
        if self.proc is None or not self.proc.is_alive():
            self._start()
        self.conn.send((module, function, tuple(args)))
        if not self.conn.poll(timeout_s):
            self.close()
            raise Defect("hang", f"{function} did not return within {timeout_s:g} s (the child was killed)", module)
        try:
            kind, value = self.conn.recv()
        except (EOFError, ConnectionResetError):
            self.proc.join(5)
            code = self.proc.exitcode
            self.close()
            what = f"signal {signal.Signals(-code).name}" if code is not None and code < 0 else f"exit status {code}"
            raise Defect("crash", f"{function} ended its process with {what}", module) from None
        if kind == "defect":
            raise Defect(*value)
        return value

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
            self.conn = None
        if self.proc is not None:
            if self.proc.is_alive():
                self.proc.kill()
            self.proc.join(5)
            self.proc = None
