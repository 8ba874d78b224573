"""Real storage servers on loopback for tests: S3 (moto's server) and HTTP that honours Range.

Why real servers: a remote dataset is read by byte range over sockets, and what a test must see is
what a user's run sends over the wire (how many bytes, which ranges, what a 403 or a stalled
connection does to the reader), so each server counts the body bytes it served per object.

Fixtures (import them into a test module or a conftest):

* ``http_server`` -- a :class:`RangeHTTPServer` over a fresh directory (``server.root``): GET and
  HEAD, one ``Range: bytes=a-b`` / ``bytes=a-`` / ``bytes=-n`` per request (206, or 416 past the
  end), 404 for what is not there; ``server.fault`` injects a 403, a stall or a dropped
  connection per request.
* ``s3_server`` -- a :class:`MotoS3` (moto's S3 in server mode on 127.0.0.1) with the AWS
  environment pointed at it (``AWS_ENDPOINT_URL``, dummy keys, region), a bucket ``server.bucket``
  and byte counting per object key.

Both give ``bytes_served`` (total body bytes), ``served`` (a list of ``(method, path, range)``)
and ``reset()``; ``upload(directory, prefix)`` copies a local dataset onto the server and returns
its URL.
"""

from __future__ import annotations

import os
import shutil
import socket
import threading
import time
from collections.abc import Callable
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

LOOPBACK = "127.0.0.1"


def free_port() -> int:
    """A TCP port on loopback that nothing listens on (for a refused connection)."""
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


class _Counter:
    def __init__(self):
        self.lock = threading.Lock()
        self.bytes_served = 0
        self.served: list[tuple[str, str, str | None]] = []
        self.bytes_by_path: dict[str, int] = {}
        self.headers: list[dict] = []  # every request's headers (HTTP server)

    def record(self, method: str, path: str, rng: str | None, nbytes: int) -> None:
        with self.lock:
            self.bytes_served += nbytes
            self.served.append((method, path, rng))
            self.bytes_by_path[path] = self.bytes_by_path.get(path, 0) + nbytes

    def reset(self) -> None:
        with self.lock:
            self.bytes_served = 0
            self.served = []
            self.bytes_by_path = {}
            self.headers = []


class _Counted:
    """What both servers give a test from their :class:`_Counter` (``self.counter``): the body
    bytes served, the requests, and a reset between the parts of a test."""

    counter: _Counter

    @property
    def bytes_served(self) -> int:
        return self.counter.bytes_served

    @property
    def served(self) -> list:
        return list(self.counter.served)

    def reset(self) -> None:
        self.counter.reset()


#: what ``RangeHTTPServer.fault(method, path)`` returns: None (serve), an HTTP status (e.g. 403),
#: ("stall", seconds) before serving, or "drop" (close the connection without an answer)
Fault = Callable[[str, str], object]


class _RangeHandler(BaseHTTPRequestHandler):
    server: RangeHTTPServer
    protocol_version = "HTTP/1.1"
    wbufsize = 1 << 16  # headers and body leave in one write: no Nagle/delayed-ACK stall per request
    disable_nagle_algorithm = True

    def log_message(self, *args) -> None:  # quiet: pytest shows failures, not request lines
        pass

    def do_HEAD(self) -> None:
        self._serve(body=False)

    def do_GET(self) -> None:
        self._serve(body=True)

    def _serve(self, body: bool) -> None:
        srv = self.server
        path = unquote(urlsplit(self.path).path)
        srv.counter.headers.append(dict(self.headers))
        fault = srv.fault(self.command, path) if srv.fault else None
        if fault == "drop":
            self.close_connection = True
            self.connection.shutdown(socket.SHUT_RDWR)
            return
        if isinstance(fault, tuple) and fault[0] == "stall":
            time.sleep(float(fault[1]))
        elif isinstance(fault, int):
            self._status(fault)
            return
        target = (srv.root / path.lstrip("/")).resolve()
        if srv.root.resolve() not in target.parents or not target.is_file():
            self._status(HTTPStatus.NOT_FOUND)
            return
        size = target.stat().st_size
        rng = self.headers.get("Range")
        start, end = 0, size
        if rng is not None:
            spec = rng.strip().removeprefix("bytes=")
            a, _, b = spec.partition("-")
            if a == "":
                start, end = max(size - int(b), 0), size
            else:
                start, end = int(a), (min(int(b) + 1, size) if b else size)
            if start >= size or start >= end:
                self.send_response(HTTPStatus.REQUESTED_RANGE_NOT_SATISFIABLE)
                self.send_header("Content-Range", f"bytes */{size}")
                self.send_header("Content-Length", "0")
                self.end_headers()
                return
            self.send_response(HTTPStatus.PARTIAL_CONTENT)
            self.send_header("Content-Range", f"bytes {start}-{end - 1}/{size}")
        else:
            self.send_response(HTTPStatus.OK)
        self.send_header("Accept-Ranges", "bytes")
        self.send_header("Content-Length", str(end - start))
        self.end_headers()
        if body:  # counted before it is sent: a client that has the bytes sees them counted
            srv.counter.record(self.command, path, rng, end - start)
            with open(target, "rb") as f:
                f.seek(start)
                self.wfile.write(f.read(end - start))

    def _status(self, status: int) -> None:
        self.send_response(status)
        self.send_header("Content-Length", "0")
        self.end_headers()


class RangeHTTPServer(_Counted, ThreadingHTTPServer):
    """Files under ``root`` over HTTP/1.1 on loopback, with Range, byte counting and faults."""

    daemon_threads = True

    def handle_error(self, request, client_address) -> None:  # a client that hung up: its business
        pass

    def __init__(self, root: Path):
        self.root = Path(root)
        self.counter = _Counter()
        self.fault: Fault | None = None
        super().__init__((LOOPBACK, 0), _RangeHandler)
        self.url = f"http://{LOOPBACK}:{self.server_address[1]}"
        self._thread = threading.Thread(target=self.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
        self._thread.start()

    def upload(self, directory: str | os.PathLike, prefix: str) -> str:
        shutil.copytree(directory, self.root / prefix, dirs_exist_ok=True)
        return f"{self.url}/{prefix}"

    def stop(self) -> None:
        self.shutdown()
        self.server_close()


class _CountingApp:
    """WSGI middleware: counts the body bytes of every GET answer, per object path."""

    def __init__(self, app, counter: _Counter):
        self.app, self.counter = app, counter

    def __call__(self, environ, start_response):
        method, path, rng = environ["REQUEST_METHOD"], environ.get("PATH_INFO", ""), environ.get("HTTP_RANGE")
        chunks = self.app(environ, start_response)
        if method != "GET":
            return chunks
        body = [bytes(c) for c in chunks]
        if hasattr(chunks, "close"):
            chunks.close()
        self.counter.record(method, path, rng, sum(map(len, body)))
        return body


class MotoS3(_Counted):
    """moto's S3 in server mode on loopback, with a bucket and byte counting per object path
    (``/bucket/key``, path-style: what botocore sends to a custom endpoint)."""

    def __init__(self, bucket: str = "pcvr-test"):
        from moto.server import DomainDispatcherApplication, create_backend_app
        from werkzeug.serving import WSGIRequestHandler, make_server

        class QuietHandler(WSGIRequestHandler):
            disable_nagle_algorithm = True  # headers and body are two writes: no delayed-ACK stall

            def log_request(self, *args, **kwargs) -> None:
                pass

        self.counter = _Counter()
        app = _CountingApp(DomainDispatcherApplication(create_backend_app), self.counter)
        self._server = make_server(LOOPBACK, 0, app, threaded=True, request_handler=QuietHandler)
        self.endpoint = f"http://{LOOPBACK}:{self._server.server_port}"
        self.bucket = bucket
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)
        self._thread.start()
        self.client().create_bucket(Bucket=bucket)
        self.reset()

    def client(self):
        import boto3

        return boto3.client(
            "s3",
            endpoint_url=self.endpoint,
            aws_access_key_id="testing",
            aws_secret_access_key="testing",
            region_name="us-east-1",
        )

    def upload(self, directory: str | os.PathLike, prefix: str) -> str:
        """Every file under ``directory`` to ``s3://bucket/prefix/...``; meta.json last, as a
        build writes it, so the dataset is complete only once it is there."""
        client = self.client()
        files = sorted(p for p in Path(directory).rglob("*") if p.is_file())
        files.sort(key=lambda p: p.name == "meta.json")
        for p in files:
            client.upload_file(str(p), self.bucket, f"{prefix}/{p.relative_to(directory).as_posix()}")
        self.reset()
        return f"s3://{self.bucket}/{prefix}"

    def environment(self) -> dict[str, str]:
        """The AWS environment a process needs to reach this server (dummy keys)."""
        return {
            "AWS_ENDPOINT_URL": self.endpoint,
            "AWS_ACCESS_KEY_ID": "testing",
            "AWS_SECRET_ACCESS_KEY": "testing",
            "AWS_DEFAULT_REGION": "us-east-1",
        }

    def stop(self) -> None:
        self._server.shutdown()
        self._server.server_close()


@pytest.fixture
def http_server(tmp_path):
    root = tmp_path / "http-root"
    root.mkdir()
    server = RangeHTTPServer(root)
    yield server
    server.stop()


@pytest.fixture(scope="session")
def _moto_s3():
    server = MotoS3()
    yield server
    server.stop()


@pytest.fixture
def s3_server(_moto_s3, monkeypatch, tmp_path):
    """The session's moto server, its counters reset, the AWS environment of this test pointed at
    it (and away from any real configuration files of the user running the tests)."""
    for key, value in _moto_s3.environment().items():
        monkeypatch.setenv(key, value)
    monkeypatch.setenv("AWS_CONFIG_FILE", str(tmp_path / "aws-config"))
    monkeypatch.setenv("AWS_SHARED_CREDENTIALS_FILE", str(tmp_path / "aws-credentials"))
    for key in ("AWS_PROFILE", "AWS_SESSION_TOKEN", "AWS_ENDPOINT_URL_S3"):
        monkeypatch.delenv(key, raising=False)
    _moto_s3.reset()
    yield _moto_s3
    _moto_s3.reset()


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory) -> Path:
    """The autzen sample built once per test session (31 nodes in two points files): what the
    remote tests upload. Tests must not change it (upload copies it)."""
    from services.loader.build import build_dataset

    out = tmp_path_factory.mktemp("remote-ds") / "autzen.pcvr"
    build_dataset(
        [str(Path(__file__).resolve().parents[1] / "data" / "autzen_trim.laz")], str(out), leaf_size=10_000, quiet=True
    )
    return out
