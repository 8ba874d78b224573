"""Envelopes on ZeroMQ sockets (the wire format SPEC.md describes): one way to send a typed
message, one way to receive every waiting one.

Internal sockets carry two frames per message: ``[type, msgpack(envelope)]``. The first frame
lets a SUB socket subscribe by type (``zmq.SUBSCRIBE = b"pose"``) and lets any receiver skip a
type it does not know without unpacking it.

Sends from the frame loop use ``NOBLOCK``: a full queue drops the message instead of stalling a
frame (PUB drops by itself at its high-water mark; PUSH would block, so it must not).

Why :func:`receive` logs and skips instead of raising: one malformed message (bad bytes, another
major version, a field of the wrong kind, an array cut mid-element) must never stop a service
loop; each costs one warning line naming its type and sender.
"""

from __future__ import annotations

import logging

import zmq

from protocol import codec
from protocol.envelope import Envelope, ProtocolError, pack, unpack


def send_envelope(sock: zmq.Socket, env: Envelope, *, block: bool = False) -> bool:
    """Send one envelope; False when it would have blocked (the message is dropped)."""
    try:
        sock.send_multipart([env.type.encode(), pack(env)], flags=0 if block else zmq.NOBLOCK, copy=False)
        return True
    except zmq.Again:
        return False


def send(sock: zmq.Socket, msg, *, sender: str, id: str = "", block: bool = False) -> bool:
    return send_envelope(sock, codec.envelope(msg, sender=sender, id=id), block=block)


def recv(sock: zmq.Socket) -> Envelope | None:
    """One raw envelope if one is waiting, else None (tools and tests that inspect envelopes)."""
    try:
        frames = sock.recv_multipart(flags=zmq.NOBLOCK)
    except zmq.Again:
        return None
    if not frames:
        raise ProtocolError("empty message")
    return unpack(frames[-1])


def receive(sock: zmq.Socket, log: logging.Logger, limit: int = 10_000) -> list[tuple[Envelope, object]]:
    """``(envelope, message)`` for every well-formed message of a known type waiting on ``sock``
    (up to ``limit``), without blocking. Unknown types are skipped silently, malformed ones with a
    warning."""
    out = []
    for _ in range(limit):
        try:
            env = recv(sock)
        except ProtocolError as exc:
            log.warning("skipped a malformed message: %s", exc)
            continue
        if env is None:
            break
        try:
            msg = codec.decode(env)
        except (ValueError, TypeError) as exc:  # ProtocolError is a ValueError
            log.warning("skipped a malformed %r message from %s: %s", env.type, env.sender or "?", exc)
            continue
        if msg is not None:
            out.append((env, msg))
    return out
