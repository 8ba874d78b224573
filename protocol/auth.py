"""Signed API envelopes (after Jupyter's message signing): who may drive a run reachable from other hosts.

A run whose API is bound to ipc or to ``127.0.0.1``/``localhost``/``::1`` is reachable only from
this machine, and (ipc) only by this user: the run directory is 0700. Any other endpoint
(``tcp://0.0.0.0``, a host name, another interface, even ``127.0.0.2``: nothing proves it stays
local) requires every request to be signed with the run's key, a random secret in a file only its
user can read (0600; the run file names it). Why HMAC and not CURVE: the key is one file to copy
to the remote machine, any language signs with a standard library, and JSON stays the payload.
What it does not do: encrypt (tunnel over ssh when the images or values are private).

A signed message is three frames after the ROUTER's identity frames (and REQ's empty delimiter)::

    [DELIMITER, signature, header, payload]

``header`` is JSON ``{"nonce": 32 hex digits, "time": seconds since the epoch}``; ``signature`` is
the hex HMAC-SHA256, under the key, of the length-prefixed header and payload (8-byte big-endian
lengths, so no byte can move between the two). The receiver checks the signature with
:func:`hmac.compare_digest`, that ``time`` is within :data:`WINDOW_S` of its own clock and that
the nonce has not been seen within that window: a recorded request played again is refused.
Replies to a signed request are signed the same way.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import os
import secrets
import stat
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

DELIMITER = b"<PCVR|HMAC-SHA256>"
WINDOW_S = 60.0  # clocks of two machines must agree this well (NTP does)
KEY_FILE = "api.key"
MIN_KEY_BYTES = 16
LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1", "[::1]")


class AuthError(ValueError):
    """A key file that cannot be used (one sentence naming the file)."""


def requires_auth(endpoint: str) -> bool:
    """Whether an API bound at ``endpoint`` can be reached from other hosts (so every request
    must be signed): anything but ipc, inproc and tcp on exactly 127.0.0.1, localhost or ::1."""
    scheme, _, rest = endpoint.partition("://")
    if scheme in ("ipc", "inproc"):
        return False
    host = rest.rsplit(":", 1)[0] if ":" in rest else rest
    return not (scheme == "tcp" and host in LOCAL_HOSTS)


def new_key_file(path: str | os.PathLike) -> bytes:
    """A fresh random key written to ``path`` with mode 0600 (created, never overwritten)."""
    key = secrets.token_hex(32).encode()
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(key + b"\n")
    return key


def read_key_file(path: str | os.PathLike) -> bytes:
    """The key in ``path``, refused (:class:`AuthError`) when others could read it, it belongs to
    another user, or it is too short to be a secret."""
    p = Path(path)
    try:
        st = p.stat()
        data = p.read_bytes().strip()
    except OSError as exc:
        raise AuthError(f"cannot read the key file {p} ({exc.strerror or exc}).") from None
    if not stat.S_ISREG(st.st_mode):
        raise AuthError(f"the key file {p} is not a regular file.")
    if st.st_mode & 0o077:
        raise AuthError(
            f"the key file {p} can be read by other users (mode {stat.S_IMODE(st.st_mode):o}); chmod 600 it."
        )
    if st.st_uid != os.getuid():
        raise AuthError(f"the key file {p} belongs to another user (uid {st.st_uid}).")
    if len(data) < MIN_KEY_BYTES:
        raise AuthError(f"the key file {p} holds {len(data)} bytes, fewer than a key's {MIN_KEY_BYTES}.")
    return data


def signature(key: bytes, header: bytes, payload: bytes) -> bytes:
    h = hmac.new(key, digestmod=hashlib.sha256)
    for part in (header, payload):
        h.update(len(part).to_bytes(8, "big"))
        h.update(part)
    return h.hexdigest().encode()


def sign(key: bytes, payload: bytes, *, now: float | None = None) -> list[bytes]:
    """The frames that carry ``payload`` signed: ``[DELIMITER, signature, header, payload]``."""
    header = json.dumps({"nonce": secrets.token_hex(16), "time": time.time() if now is None else now}).encode()
    return [DELIMITER, signature(key, header, payload), header, payload]


@dataclass(frozen=True)
class Signed:
    """The signing frames of a received message (``None`` in :func:`split` when it had none)."""

    signature: bytes
    header: bytes


def split(frames: list[bytes]) -> tuple[list[bytes], Signed | None, bytes]:
    """``(routing prefix, signing frames or None, payload)`` of a received multipart message."""
    if len(frames) >= 4 and frames[-4] == DELIMITER:
        return list(frames[:-4]), Signed(bytes(frames[-3]), bytes(frames[-2])), frames[-1]
    return list(frames[:-1]), None, frames[-1]


class Verifier:
    """Checks signed messages under one key: signature, time window, nonces not seen before."""

    def __init__(self, key: bytes, window_s: float = WINDOW_S, max_nonces: int = 1_000_000):
        self.key = key
        self.window_s = window_s
        self.max_nonces = max_nonces
        self._seen: OrderedDict[str, float] = OrderedDict()  # nonce -> its message's time, oldest first

    def check(self, signed: Signed | None, payload: bytes, *, now: float | None = None) -> str | None:
        """None when the message is authentic and new; otherwise why not (one phrase)."""
        if signed is None:
            return "it is not signed (this run's API needs its key: --key-file, or the run file)"
        if not signature_matches(self.key, signed, payload):
            return "its signature does not match this run's key"
        try:
            header = json.loads(signed.header)
            nonce, sent = str(header["nonce"]), float(header["time"])
        except (ValueError, TypeError, KeyError):
            return "its signing header is not {nonce, time}"
        now = time.time() if now is None else now
        if not math.isfinite(sent) or abs(now - sent) > self.window_s:
            return (
                f"it was signed {now - sent:.0f} s from now, outside the {self.window_s:.0f} s window (clocks apart?)"
            )
        while self._seen and next(iter(self._seen.values())) < now - self.window_s:
            self._seen.popitem(last=False)
        if nonce in self._seen:
            return "it replays a message already received"
        if len(self._seen) >= self.max_nonces:
            return "too many requests in the replay window"
        self._seen[nonce] = sent
        return None


def signature_matches(key: bytes, signed: Signed, payload: bytes) -> bool:
    """Whether ``signed`` is ``payload``'s signature under ``key`` (no replay check: replies)."""
    return hmac.compare_digest(signature(key, signed.header, payload), signed.signature)
