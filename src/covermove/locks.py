"""One writer per folder: a run or reproduction folder is claimed by the process that writes into it.

The claim is an advisory ``flock`` on ``FOLDER/.covermove.lock``, which also records the owner's pid and host for
the message another process gets. The kernel drops the lock when its owner exits in any way (``kill -9``
included), so a lock left by a dead process is stale by construction and the next claim simply takes it.
"""

from __future__ import annotations

import fcntl
import os
import socket
from pathlib import Path
from types import TracebackType

from covermove.errors import CovermoveError

LOCK_NAME = ".covermove.lock"


class FolderLock:
    """An exclusive claim on ``folder`` (created if missing) for as long as the ``with`` block runs."""

    def __init__(self, folder: str | Path, what: str = "folder") -> None:
        self.folder, self.what = Path(folder), what
        self._fd: int | None = None

    @property
    def path(self) -> Path:
        return self.folder / LOCK_NAME

    def acquire(self) -> FolderLock:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise CovermoveError(f"{self.folder}: cannot use this {self.what} ({exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            owner = _read_owner(fd)
            os.close(fd)
            raise CovermoveError(
                f"{self.folder}: this {self.what} is in use by another covermove process ({owner}); wait for it to "
                "end or use another folder"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor drops the flock
            self._fd = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(
        self, kind: type[BaseException] | None, value: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self.release()


def _read_owner(fd: int) -> str:
    try:
        text = os.pread(fd, 200, 0).decode("utf-8", "replace").strip()
    except OSError:
        text = ""
    return text or "owner unknown"
