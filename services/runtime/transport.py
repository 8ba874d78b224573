"""Framing of envelopes on ZeroMQ sockets (the wire format SPEC.md describes).

Internal sockets carry two frames per message: ``[type, msgpack(envelope)]``. The first frame
lets a SUB socket subscribe by type (``zmq.SUBSCRIBE = b"pose"``) and lets any receiver skip a
type it does not know without unpacking it. The public API carries one JSON frame (after the
ROUTER's identity frames).

Sends from the frame loop use ``NOBLOCK``: a full queue drops the message instead of stalling a
frame (PUB drops by itself at its high-water mark; PUSH would block, so it must not).
"""
from __future__ import annotations

import zmq

from protocol import messages
from protocol.envelope import Envelope, ProtocolError, pack, unpack


def send(sock: zmq.Socket, env: Envelope, *, block: bool = False) -> bool:
    """Send one envelope; False when it would have blocked (the message is dropped)."""
    try:
        sock.send_multipart([env.type.encode(), pack(env)], flags=0 if block else zmq.NOBLOCK, copy=False)
        return True
    except zmq.Again:
        return False


def send_msg(sock: zmq.Socket, msg, *, sender: str, id: str = "", block: bool = False) -> bool:
    return send(sock, messages.envelope(msg, sender=sender, id=id), block=block)


def recv(sock: zmq.Socket) -> Envelope | None:
    """One envelope if one is waiting, else None. Malformed or foreign-major messages raise."""
    try:
        frames = sock.recv_multipart(flags=zmq.NOBLOCK)
    except zmq.Again:
        return None
    if not frames:
        raise ProtocolError("empty message")
    return unpack(frames[-1])


def drain(sock: zmq.Socket, limit: int = 10_000, on_error=None):
    """Every envelope waiting on ``sock`` (up to ``limit``), without blocking."""
    out = []
    for _ in range(limit):
        try:
            env = recv(sock)
        except ProtocolError as exc:
            if on_error is not None:
                on_error(exc)
            continue
        if env is None:
            break
        out.append(env)
    return out
