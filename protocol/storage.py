"""Where a dataset's bytes come from: a local directory, an HTTP(S) server, or any fsspec URL.

A :class:`Store` is a dataset's root; it reads small objects whole (``meta.json``,
``hierarchy.arrow``) and opens a :class:`ByteSource` per points file, which answers byte ranges:
``os.pread`` for local files (no memory map: a file truncated under a reader is a short read, not
a SIGBUS), one ranged GET per range for ``http(s)://`` (the standard library's ``http.client``,
one keep-alive connection per thread), ``fs.cat_file(path, start, end)`` for every other fsspec
filesystem (``s3://`` through s3fs, which reads credentials from the usual AWS environment and
config files and the endpoint from ``AWS_ENDPOINT_URL``). Remote sources go through a
:class:`~protocol.block_cache.BlockCache` when one is given.

Why in protocol: every service opens datasets through :mod:`protocol.dataset` (lod and
interaction read the hierarchy, the loader the points), so the reader's byte sources sit beside
it; fsspec is imported only when a non-HTTP URL is opened.

Errors are :class:`~protocol.dataset_errors.StorageError` sentences naming the object by its URL
with any user name, password and query string (a presigned URL's signature) left out: no secret
reaches a log or a terminal.
"""

from __future__ import annotations

import base64
import hashlib
import http.client
import logging
import os
import socket
import ssl
import threading
from pathlib import Path
from urllib.parse import unquote, urlsplit, urlunsplit

from protocol.block_cache import BlockCache
from protocol.dataset_errors import StorageError

HTTP_TIMEOUT_S = float(os.environ.get("PCVR_HTTP_TIMEOUT", "20"))  # per request: connect, each wait for bytes
TAIL_BYTES = 64 * 1024  # fetched from a file's end at open: its footer (and the size) in one request
COALESCE_GAP = 64  # ranges this close (Arrow pads buffers to 8 or 64 bytes) are fetched as one


def coalesce(ranges: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """``[offset, length]`` ranges merged where they touch or nearly do (Arrow's padding)."""
    out: list[list[int]] = []
    for off, length in sorted(r for r in ranges if r[1] > 0):
        if out and off - (out[-1][0] + out[-1][1]) <= COALESCE_GAP:
            out[-1][1] = max(out[-1][1], off + length - out[-1][0])
        else:
            out.append([off, length])
    return [(a, b) for a, b in out]


def is_url(location: str | os.PathLike) -> bool:
    text = str(location)
    return "://" in text and not text.startswith("file://")


def display_url(url: str) -> str:
    """``url`` without user info and query: what messages and logs may show."""
    parts = urlsplit(url)
    host = parts.hostname or ""
    if parts.port:
        host = f"{host}:{parts.port}"
    return urlunsplit((parts.scheme, host, parts.path, "", ""))


class ByteSource:
    """Byte ranges of one object. ``read`` returns fewer bytes than asked only at the end of the
    object (a truncated file): callers compare lengths."""

    name: str = ""
    #: whether :meth:`read_ranges` serves each range from a cache of its own (remote sources)
    caches_ranges: bool = False

    def tail(self, n: int) -> tuple[int, bytes]:
        """(the object's size, its last ``min(n, size)`` bytes)."""
        raise NotImplementedError

    def read(self, offset: int, length: int) -> bytes:
        raise NotImplementedError

    def read_into(self, offset: int, view: memoryview) -> int:
        """Fill ``view`` from ``offset``; returns the bytes read (short at the end of the object)."""
        data = self.read(offset, len(view))
        view[: len(data)] = data
        return len(data)

    def read_ranges(self, ranges: list[tuple[int, int]]) -> list[bytes]:
        """The bytes of each ``(offset, length)``, ranges that (nearly) touch fetched as one."""
        return _split(ranges, {r: self.read(*r) for r in coalesce(ranges)})

    def close(self) -> None:
        pass


class LocalSource(ByteSource):
    def __init__(self, path: Path):
        self.path = path
        self.name = str(path)
        try:
            self.fd = os.open(path, os.O_RDONLY)
        except FileNotFoundError:
            raise StorageError(f"{path} does not exist.", "missing") from None
        except PermissionError:
            raise StorageError(f"{path} is not readable (permission denied).", "denied") from None

    def size(self) -> int:
        return os.fstat(self.fd).st_size

    def tail(self, n: int) -> tuple[int, bytes]:
        size = self.size()
        start = max(size - n, 0)
        return size, os.pread(self.fd, size - start, start)

    def read(self, offset: int, length: int) -> bytes:
        return os.pread(self.fd, length, offset)

    def read_into(self, offset: int, view: memoryview) -> int:
        done = 0
        while done < len(view):  # preadv may return less than asked before the end of the file
            n = os.preadv(self.fd, [view[done:]], offset + done)
            if n == 0:
                break
            done += n
        return done

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


class Store:
    """A dataset's root. ``where(rel)`` names an object in messages."""

    location: str = ""
    remote: bool = False
    #: transfer counters of the remote objects (requests, bytes_fetched, cache_hits, cache_bytes)
    stats: dict

    def where(self, rel: str) -> str:
        raise NotImplementedError

    def read_whole(self, rel: str, cached: bool = False) -> bytes:
        raise NotImplementedError

    def source(self, rel: str) -> ByteSource:
        raise NotImplementedError

    def bind_cache(self, identity: bytes) -> None:
        """Key this store's cached blocks by ``identity`` (the dataset's meta.json): a dataset
        rebuilt under the same URL never reads the old one's blocks."""

    def close(self) -> None:
        pass


class LocalStore(Store):
    def __init__(self, root: str | os.PathLike):
        self.root = Path(str(root).removeprefix("file://"))
        self.location = str(self.root)
        self.stats = {}

    def where(self, rel: str) -> str:
        return str(self.root / rel)

    def read_whole(self, rel: str, cached: bool = False) -> bytes:
        try:
            return (self.root / rel).read_bytes()
        except FileNotFoundError:
            raise StorageError(f"{self.root / rel} does not exist.", "missing") from None
        except IsADirectoryError:
            raise StorageError(f"{self.root / rel} is a directory, not a file.", "missing") from None
        except PermissionError:
            raise StorageError(f"{self.root / rel} is not readable (permission denied).", "denied") from None

    def source(self, rel: str) -> ByteSource:
        return LocalSource(self.root / rel)


class RemoteStore(Store):
    """What HTTP and fsspec stores share: counters and the block cache."""

    remote = True

    def __init__(self, url: str, cache: BlockCache | None):
        self.url = url.rstrip("/")
        self.location = display_url(self.url)
        self.cache = cache
        self._namespace = hashlib.sha256(self.location.encode()).hexdigest()[:16]
        self._lock = threading.Lock()
        self.stats = {"requests": 0, "bytes_fetched": 0, "cache_hits": 0, "cache_bytes": 0}

    def where(self, rel: str) -> str:
        return f"{self.location}/{rel}"

    def bind_cache(self, identity: bytes) -> None:
        self._namespace = hashlib.sha256(self.location.encode() + b"\0" + identity).hexdigest()[:16]

    def count(self, nbytes: int, hit: bool = False) -> None:
        with self._lock:
            if hit:
                self.stats["cache_hits"] += 1
                self.stats["cache_bytes"] += nbytes
            else:
                self.stats["requests"] += 1
                self.stats["bytes_fetched"] += nbytes

    def lookup(self, key: str) -> bytes | None:
        if self.cache is None:
            return None
        data = self.cache.get(f"{self._namespace}|{key}")
        if data is not None:
            self.count(len(data), hit=True)
        return data

    def keep(self, key: str, data: bytes) -> None:
        if self.cache is not None:
            self.cache.put(f"{self._namespace}|{key}", data)

    def cached(self, key: str, fetch):
        """``fetch()``'s bytes, from the cache when it holds them under ``key``; only whole
        answers are kept (``fetch`` returns ``(bytes, keep)``)."""
        full = f"{self._namespace}|{key}"
        if self.cache is not None:
            data = self.cache.get(full)
            if data is not None:
                self.count(len(data), hit=True)
                return data
        data, keep = fetch()
        if keep and self.cache is not None:
            self.cache.put(full, data)
        return data

    def read_whole(self, rel: str, cached: bool = False) -> bytes:
        if cached:
            return self.cached(f"{rel}|whole", lambda: (self._fetch_whole(rel), True))
        return self._fetch_whole(rel)

    def _fetch_whole(self, rel: str) -> bytes:
        raise NotImplementedError

    def source(self, rel: str) -> ByteSource:
        return CachedSource(self, rel, self._raw_source(rel))

    def _raw_source(self, rel: str) -> ByteSource:
        raise NotImplementedError


def _split(ranges: list[tuple[int, int]], fetched: dict[tuple[int, int], bytes]) -> list[bytes]:
    """Each range's bytes out of the coalesced ``fetched`` ranges that hold it (short at an end)."""
    out = []
    for off, length in ranges:
        for (c_off, c_len), data in fetched.items():
            if c_off <= off and off + length <= c_off + c_len:
                out.append(data[off - c_off : off - c_off + length])
                break
        else:
            out.append(b"")
    return out


class CachedSource(ByteSource):
    """A remote object's byte ranges through its store's block cache (whole answers only)."""

    caches_ranges = True

    def __init__(self, store: RemoteStore, rel: str, raw: ByteSource):
        self.store, self.rel, self.raw = store, rel, raw
        self.name = raw.name

    def tail(self, n: int) -> tuple[int, bytes]:
        def fetch():
            size, data = self.raw.tail(n)
            return size.to_bytes(8, "little") + data, True

        blob = self.store.cached(f"{self.rel}|tail|{n}", fetch)
        return int.from_bytes(blob[:8], "little"), blob[8:]

    def read(self, offset: int, length: int) -> bytes:
        def fetch():
            data = self.raw.read(offset, length)
            return data, len(data) == length

        return self.store.cached(f"{self.rel}|{offset}|{length}", fetch)

    def read_ranges(self, ranges: list[tuple[int, int]]) -> list[bytes]:
        """Each range a cache block of its own; the missing ones fetched together where they
        (nearly) touch, then kept one by one, so a column read for one scheme serves the next."""
        got = {r: self.store.lookup(f"{self.rel}|{r[0]}|{r[1]}") for r in ranges}
        missing = [r for r, data in got.items() if data is None]
        if missing:
            fetched = {r: self.raw.read(*r) for r in coalesce(missing)}
            for r, data in zip(missing, _split(missing, fetched)):
                got[r] = data
                if len(data) == r[1]:
                    self.store.keep(f"{self.rel}|{r[0]}|{r[1]}", data)
        return [got[r] for r in ranges]

    def close(self) -> None:
        self.raw.close()


# --- HTTP(S) -------------------------------------------------------------------------------------


class HTTPStore(RemoteStore):
    """Objects under an ``http(s)://`` URL, read with ranged GETs (a server that ignores Range is
    refused, never downloaded whole)."""

    def __init__(self, url: str, cache: BlockCache | None = None, timeout: float = HTTP_TIMEOUT_S):
        super().__init__(url, cache)
        parts = urlsplit(self.url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise StorageError(f"{self.location} is not an http(s) URL with a host.", "unreachable")
        self.scheme, self.host, self.port = parts.scheme, parts.hostname, parts.port
        self.base_path = parts.path.rstrip("/")
        self.query = parts.query
        self.auth = None  # user:password in the URL: HTTP Basic, never shown (display_url drops it)
        if parts.username is not None:
            token = f"{unquote(parts.username)}:{unquote(parts.password or '')}".encode()
            self.auth = "Basic " + base64.b64encode(token).decode()
        self.timeout = timeout
        self._local = threading.local()

    def _connection(self) -> http.client.HTTPConnection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            if self.scheme == "https":
                conn = http.client.HTTPSConnection(
                    self.host, self.port, timeout=self.timeout, context=ssl.create_default_context()
                )
            else:
                conn = http.client.HTTPConnection(self.host, self.port, timeout=self.timeout)
            self._local.conn = conn
        return conn

    def _drop_connection(self) -> None:
        conn = getattr(self._local, "conn", None)
        if conn is not None:
            conn.close()
            self._local.conn = None

    def request(self, rel: str, rng: str | None) -> tuple[int, dict, bytes]:
        """(status, headers, body) of one GET; a connection error is a StorageError."""
        path = f"{self.base_path}/{rel}" + (f"?{self.query}" if self.query else "")
        headers = {"Range": rng} if rng else {}
        if self.auth:
            headers["Authorization"] = self.auth
        for attempt in (0, 1):  # a keep-alive connection the server closed meanwhile: once more, fresh
            conn = self._connection()
            try:
                conn.request("GET", path, headers=headers)
                resp = conn.getresponse()
                body = resp.read()
                if resp.will_close:
                    self._drop_connection()
                self.count(len(body))
                return resp.status, {k.lower(): v for k, v in resp.getheaders()}, body
            except (http.client.RemoteDisconnected, BrokenPipeError, ConnectionResetError) as exc:
                self._drop_connection()
                if attempt == 0 and isinstance(exc, http.client.RemoteDisconnected | BrokenPipeError):
                    continue
                raise StorageError(f"{self.where(rel)}: the server dropped the connection.", "transient") from None
            except ConnectionRefusedError:
                self._drop_connection()
                raise StorageError(
                    f"{self.where(rel)}: the connection was refused (is the server running?).", "unreachable"
                ) from None
            except socket.gaierror:
                self._drop_connection()
                raise StorageError(f"{self.where(rel)}: the host {self.host} is unknown.", "unreachable") from None
            except TimeoutError:
                self._drop_connection()
                raise StorageError(f"{self.where(rel)}: no answer within {self.timeout:g} s.", "transient") from None
            except (http.client.HTTPException, OSError) as exc:
                self._drop_connection()
                raise StorageError(
                    f"{self.where(rel)}: the transfer failed ({exc.__class__.__name__}).", "transient"
                ) from None
        raise AssertionError("unreachable")

    def check_status(self, rel: str, status: int, ranged: bool) -> None:
        if status in (200, 206) and (status == 206 or not ranged):
            return
        where = self.where(rel)
        if status == 200:
            raise StorageError(
                f"{where}: the server does not honour byte ranges (it sent the whole object).", "protocol"
            )
        if status == 404 or status == 410:
            raise StorageError(f"{where} does not exist (HTTP {status}).", "missing")
        if status in (401, 403):
            raise StorageError(f"{where}: access denied (HTTP {status}).", "denied")
        if status == 429 or status >= 500:
            raise StorageError(f"{where}: the server answered HTTP {status}.", "transient")
        raise StorageError(f"{where}: the server answered HTTP {status}.", "protocol")

    def _fetch_whole(self, rel: str) -> bytes:
        status, _, body = self.request(rel, None)
        self.check_status(rel, status, ranged=False)
        return body

    def _raw_source(self, rel: str) -> ByteSource:
        return HTTPSource(self, rel)


def _content_range_total(value: str | None) -> int | None:
    if not value or "/" not in value:
        return None
    total = value.rsplit("/", 1)[1].strip()
    return int(total) if total.isdigit() else None


class HTTPSource(ByteSource):
    def __init__(self, store: HTTPStore, rel: str):
        self.store, self.rel = store, rel
        self.name = store.where(rel)

    def tail(self, n: int) -> tuple[int, bytes]:
        status, headers, body = self.store.request(self.rel, f"bytes=-{n}")
        if status == 416:
            return 0, b""
        self.store.check_status(self.rel, status, ranged=True)
        total = _content_range_total(headers.get("content-range"))
        if total is None:
            raise StorageError(f"{self.name}: the server's answer has no object size (Content-Range).", "protocol")
        return total, body

    def read(self, offset: int, length: int) -> bytes:
        if length <= 0:
            return b""
        status, _, body = self.store.request(self.rel, f"bytes={offset}-{offset + length - 1}")
        if status == 416:
            return b""
        self.store.check_status(self.rel, status, ranged=True)
        return body[:length]


# --- fsspec (s3:// and the rest) -----------------------------------------------------------------


def _fsspec_options(protocol: str) -> dict:
    """Timeouts and a bounded retry for s3: a refused endpoint fails in seconds, not minutes.
    Credentials and the endpoint are botocore's own (environment, ``~/.aws``,
    ``AWS_ENDPOINT_URL``), which it honours from 1.31 on."""
    if protocol in ("s3", "s3a"):
        return {
            "config_kwargs": {
                "connect_timeout": 5,
                "read_timeout": HTTP_TIMEOUT_S,
                "retries": {"max_attempts": 2, "mode": "standard"},
            },
        }
    return {}


def _fsspec_error(exc: BaseException, where: str) -> StorageError:
    text = f"{exc.__class__.__name__} {exc}"
    if isinstance(exc, FileNotFoundError) or "NoSuchKey" in text or "NoSuchBucket" in text:
        return StorageError(f"{where} does not exist.", "missing")
    if isinstance(exc, PermissionError) or "AccessDenied" in text or "Forbidden" in text or "403" in text:
        return StorageError(f"{where}: access denied.", "denied")
    if "InvalidAccessKeyId" in text or "SignatureDoesNotMatch" in text or "NoCredentials" in text:
        return StorageError(f"{where}: access denied (the credentials were not accepted).", "denied")
    if "Could not connect" in text or "Connect call failed" in text or isinstance(exc, ConnectionRefusedError):
        return StorageError(f"{where}: the connection was refused (is the endpoint right?).", "unreachable")
    if "Name or service not known" in text or "nodename nor servname" in text:
        return StorageError(f"{where}: the host is unknown.", "unreachable")
    return StorageError(f"{where}: the transfer failed ({exc.__class__.__name__}).", "transient")


#: libraries whose INFO lines (where credentials and endpoints were found) are not the run's news
QUIET_LOGGERS = ("botocore", "aiobotocore", "s3fs", "fsspec", "urllib3")


class FsspecStore(RemoteStore):
    def __init__(self, url: str, cache: BlockCache | None = None):
        super().__init__(url, cache)
        for name in QUIET_LOGGERS:
            logging.getLogger(name).setLevel(logging.WARNING)
        try:
            import fsspec
        except ImportError:  # pragma: no cover - a dependency of pcvr
            raise StorageError(
                f"{self.location}: reading URLs needs fsspec (pip install fsspec).", "protocol"
            ) from None
        protocol = urlsplit(self.url).scheme
        try:
            self.fs, self.root = fsspec.core.url_to_fs(self.url, **_fsspec_options(protocol))
        except (ImportError, ValueError) as exc:
            raise StorageError(
                f"{self.location}: no filesystem for {protocol}:// ({str(exc).splitlines()[0]}).", "protocol"
            ) from None
        self.root = self.root.rstrip("/")
        if hasattr(self.fs, "retries"):  # s3fs's own retry of botocore's errors (5 by default, with backoff)
            self.fs.retries = 2

    def call(self, rel: str, fn, *args, **kwargs):
        try:
            return fn(f"{self.root}/{rel}", *args, **kwargs)
        except StorageError:
            raise
        except Exception as exc:  # s3fs, botocore and aiohttp raise their own types
            error = _fsspec_error(exc, self.where(rel))
            detail = f"{exc!r} {exc.__cause__!r}"  # not shown: it may hold a request
            error.past_end = "InvalidRange" in detail or "range is not satisfiable" in detail
            raise error from None

    def _fetch_whole(self, rel: str) -> bytes:
        data = self.call(rel, self.fs.cat_file)
        self.count(len(data))
        return data

    def _raw_source(self, rel: str) -> ByteSource:
        return FsspecSource(self, rel)


class FsspecSource(ByteSource):
    def __init__(self, store: FsspecStore, rel: str):
        self.store, self.rel = store, rel
        self.name = store.where(rel)
        self.size: int | None = None

    def tail(self, n: int) -> tuple[int, bytes]:
        size = int(self.store.call(self.rel, self.store.fs.size))
        self.size = size
        data = self.store.call(self.rel, self.store.fs.cat_file, start=max(size - n, 0), end=size) if size else b""
        self.store.count(len(data))
        return size, data

    def read(self, offset: int, length: int) -> bytes:
        if length <= 0:
            return b""
        end = offset + length
        try:
            data = self.store.call(self.rel, self.store.fs.cat_file, start=offset, end=end)
        except StorageError as exc:
            if getattr(exc, "past_end", False):  # the object is shorter now: a short read, not a fault
                return b""
            raise
        self.store.count(len(data))
        return data[:length]


def open_store(location: str | os.PathLike, cache: BlockCache | None = None) -> Store:
    """The store of a dataset path or URL; ``cache`` serves remote stores' blocks."""
    text = str(location)
    if not is_url(text):
        return LocalStore(text)
    scheme = urlsplit(text).scheme.lower()
    if scheme in ("http", "https"):
        return HTTPStore(text, cache)
    return FsspecStore(text, cache)
