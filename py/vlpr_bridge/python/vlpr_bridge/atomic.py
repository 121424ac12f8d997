"""Files that are never half-written: every writer of the package goes through :func:`atomic_path`.

The content goes to a temporary file in the destination's folder (same file system), is flushed and
fsynced, and is then renamed over the destination (``os.replace``, atomic on POSIX). A writer killed
at any point leaves either the old file or the new one, plus at most a stray ``.tmp-*`` file that the
next write of the same destination does not read.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


def _fsync_dir(d: Path) -> None:
    try:
        fd = os.open(str(d), os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(dest: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yields a temporary path next to ``dest``; on a clean exit it is fsynced and renamed to ``dest``,
    on an exception it is removed and ``dest`` is untouched. ``suffix`` (default: ``dest``'s) is kept
    on the temporary name for writers that insist on an extension (``np.savez``)."""
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    sfx = dest.suffix if suffix is None else suffix
    fd, name = tempfile.mkstemp(prefix=f".{dest.name}.tmp-", suffix=sfx, dir=str(dest.parent))
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with tmp.open("rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, dest)
        _fsync_dir(dest.parent)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def atomic_write_bytes(dest: str | Path, data: bytes) -> Path:
    """Writes ``data`` to ``dest`` atomically."""
    with atomic_path(dest) as tmp:
        tmp.write_bytes(data)
    return Path(dest)


def atomic_write_text(dest: str | Path, text: str) -> Path:
    """Writes ``text`` (UTF-8) to ``dest`` atomically."""
    return atomic_write_bytes(dest, text.encode("utf-8"))
