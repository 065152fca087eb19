"""Files: atomic writes (a result is either written whole or not at all) and safe reads.

Everything covermove reads back — plans, run folders, job records, protocols, cached references — is input: a read
opens only a regular file (a FIFO would block forever), of bounded size, and turns every way it can fail into one
line naming the file (:class:`~covermove.errors.CovermoveError`).
"""

from __future__ import annotations

import json
import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from covermove.errors import CovermoveError

READ_LIMIT = 64 * 2**20
"""The largest JSON, TOML or CSV file covermove reads (bytes); its own files are far smaller."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: str | Path, write: Callable[[str], None], suffix: str = ".tmp") -> None:
    """Call ``write(tmp)`` on a temporary file next to ``path`` (ending in ``suffix``, for writers that read the
    format from the name), then rename it to ``path``: the file is written whole or not at all."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
        os.close(fd)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 would hide results from other users
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and an atomic rename."""

    def write(tmp: str) -> None:
        with open(tmp, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())

    write_atomic(path, write)


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    write_bytes_atomic(path, text.encode("utf-8"))


# --------------------------------------------------------------------------- safe reads


def regular_file(path: str | Path, limit: int = READ_LIMIT) -> Path:
    """``path`` itself if it is a regular file of at most ``limit`` bytes; else a one-line error (missing, not a
    regular file, too large, unreadable)."""
    path = Path(path)
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise CovermoveError(f"{path}: missing") from None
    except (OSError, ValueError) as exc:  # permissions, a name too long, a NUL byte
        raise CovermoveError(f"{path}: cannot read ({getattr(exc, 'strerror', None) or exc})") from None
    if not stat.S_ISREG(info.st_mode):
        raise CovermoveError(f"{path}: not a regular file")
    if info.st_size > limit:
        raise CovermoveError(f"{path}: too large ({info.st_size:,} bytes, limit {limit:,})")
    return path


def read_bytes(path: str | Path, limit: int = READ_LIMIT) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (see :func:`regular_file`)."""
    path = regular_file(path, limit)
    try:
        return path.read_bytes()
    except OSError as exc:
        raise CovermoveError(f"{path}: cannot read ({exc.strerror or exc})") from None


def read_text(path: str | Path, limit: int = READ_LIMIT) -> str:
    """The UTF-8 text of a regular file of at most ``limit`` bytes."""
    data = read_bytes(path, limit)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise CovermoveError(f"{path}: not UTF-8 text") from None


def read_json(path: str | Path, limit: int = READ_LIMIT) -> Any:
    """The JSON value of a regular file (strict: no NaN or infinity); malformed JSON is a one-line error."""
    text = read_text(path, limit)
    try:
        return json.loads(text, parse_constant=_no_constant)
    except (ValueError, RecursionError) as exc:
        detail = " ".join(str(exc).split())[:120] if isinstance(exc, ValueError) else "nested too deeply"
        raise CovermoveError(f"{path}: malformed JSON ({detail})") from None


def write_json(path: str | Path, data: Any, indent: int | None = 1) -> None:
    """``data`` as strict JSON (no NaN or infinity), written atomically."""
    write_text_atomic(path, json.dumps(data, indent=indent, allow_nan=False) + "\n")


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not JSON")
