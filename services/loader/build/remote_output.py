"""A dataset written to object storage (any fsspec URL: s3://bucket/x.pcvr, gcs://, ...).

Object stores have no rename, so a remote dataset cannot appear atomically the way a local one
does: the build writes the node files straight to their objects, uploads the hierarchy and the
top of the tree, and writes ``meta.json`` last; a reader treats a dataset without ``meta.json``
as incomplete, and a failed build removes every object it wrote. Credentials and the endpoint
come from the usual AWS environment and files (``AWS_ENDPOINT_URL`` included) through s3fs.
"""

from __future__ import annotations

import posixpath

import pyarrow as pa

from protocol.dataset import META_FILE
from services.runtime.errors import UserError


def is_url(path: str) -> bool:
    return "://" in str(path)


def open_sink(path: str):
    """A pyarrow output stream on a local path or an fsspec URL."""
    if not is_url(path):
        return pa.OSFile(path, "wb")
    import fsspec

    return pa.PythonFile(fsspec.open(path, "wb").open(), mode="w")


class RemoteDataset:
    def __init__(self, url: str, force: bool):
        try:
            import fsspec

            self.fs, root = fsspec.url_to_fs(url)
        except (ImportError, ValueError) as exc:
            raise UserError(f"{url}: cannot write there ({exc}).") from None
        self.url = url.rstrip("/")
        self.root = root.rstrip("/")
        try:
            exists = self.fs.exists(posixpath.join(self.root, META_FILE))
        except Exception as exc:
            raise UserError(f"{url}: cannot reach the storage ({type(exc).__name__}: {exc}).") from None
        if exists and not force:
            raise UserError(f"{url} already exists (use --force to replace it).")
        if exists:
            self.remove()

    def path(self, relative: str) -> str:
        return f"{self.url}/{relative}"

    def upload(self, local: str, relative: str) -> None:
        self.fs.put_file(local, posixpath.join(self.root, relative))

    def write_meta(self, text: str) -> None:
        with self.fs.open(posixpath.join(self.root, META_FILE), "w") as fh:
            fh.write(text)

    def remove(self) -> None:
        try:
            if self.fs.exists(self.root):
                self.fs.rm(self.root, recursive=True)
        except FileNotFoundError:
            pass
