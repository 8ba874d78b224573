"""What reading a dataset raises: one sentence each, for the user (exit status 2) or the logs.

Apart from :mod:`protocol.dataset` so that the byte sources (:mod:`protocol.storage`), which the
dataset reader stands on, raise the same errors without importing the reader.
"""

from __future__ import annotations


class DatasetError(Exception):
    """A dataset is missing, incomplete, or of a format this code cannot read (one sentence)."""


class StorageError(DatasetError):
    """An object of a dataset could not be fetched (one sentence naming its URL, never a secret).

    ``kind`` says what a reader does about it: ``missing`` (404, no such file: the object is not
    there), ``denied`` (401/403), ``unreachable`` (refused connection, unknown host), ``protocol``
    (a server that does not honour byte ranges) are permanent; ``transient`` (a timeout, a dropped
    connection, a 5xx or a throttle) may succeed when tried again."""

    KINDS = ("missing", "denied", "unreachable", "protocol", "transient")

    def __init__(self, message: str, kind: str):
        super().__init__(message)
        assert kind in self.KINDS, kind
        self.kind = kind

    @property
    def transient(self) -> bool:
        return self.kind == "transient"
