"""Claim files: two invocations of one pipeline on the same runs folder share its jobs instead of both running them.

A job is claimed by holding an exclusive advisory lock on its claim file (``flock``; on NFS, Linux maps it to a
byte-range lock the server arbitrates between hosts) for as long as the job runs, with ``"{host} {pid}"`` written
in it for the messages. The kernel drops the lock when its process ends, however it ends, so a killed run's claim
frees itself: no takeover step, and so no race between two invocations that find the same stale claim. A file
naming another host with no lock held is still trusted (a filesystem without working locks across hosts), and the
message names the file to delete if that host's run is gone too; so is one naming a live process of this host
(a filesystem without locks, where the text is all there is).
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

try:
    import fcntl
except ImportError:  # Windows
    fcntl = None  # type: ignore[assignment]
    import msvcrt

__all__ = ["claim", "held_by", "release"]

_HELD: dict[Path, int] = {}
"""Claim path (absolute) → the open descriptor whose lock is this process's claim."""


def _me() -> str:
    return f"{socket.gethostname()} {os.getpid()}"


def _try_lock(fd: int) -> bool:
    """Take the exclusive lock of ``fd`` without waiting; ``False`` when another open of the file holds it."""
    try:
        if fcntl is not None:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        else:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
    except (BlockingIOError, PermissionError):  # held (flock: EWOULDBLOCK; msvcrt: EACCES)
        return False
    except OSError:  # no locks on this filesystem (ENOLCK): the file's text alone decides, as across hosts
        return True
    return True


def _read(fd: int) -> str:
    os.lseek(fd, 0, os.SEEK_SET)
    return os.read(fd, 4096).decode(errors="replace").strip()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        pass
    return True


def _unlocked_holder(text: str) -> str | None:
    """Who an unlocked claim file's ``text`` still counts as holding it: another host's claim (trusted: its lock may
    not reach this host), or a live process of this host (a filesystem without locks); ``None`` for a process of
    this host that is gone, or an empty file."""
    host, _, pid = text.partition(" ")
    if host != socket.gethostname():
        return text or None
    return text if pid.isdigit() and _alive(int(pid)) else None


def _open_locked(path: Path) -> int | None:
    """A descriptor of ``path`` (created if missing) holding its lock, or ``None`` when another holds the lock."""
    while True:
        fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o644)
        if not _try_lock(fd):
            os.close(fd)
            return None
        try:
            current = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            current = False
        if current:
            return fd
        os.close(fd)  # locked the file of a claim released (removed) meanwhile: lock the one there now


def held_by(path: Path) -> str | None:
    """Who holds claim ``path`` (``"host pid"``), or ``None`` when nobody does (no file, or no lock and no other
    host named in it). Probing takes the lock for an instant: a claim tried at that instant reads as held."""
    try:
        fd = os.open(path, os.O_RDWR)
    except FileNotFoundError:
        return None
    try:
        if not _try_lock(fd):
            return _read(fd) or "another invocation"  # empty: its holder is writing it right now
        return _unlocked_holder(_read(fd))
    finally:
        os.close(fd)  # drops the probe's lock


def claim(path: Path) -> str | None:
    """Claim ``path`` for this process until :func:`release` (or the process ends). Returns ``None`` when claimed,
    else who holds it (``"host pid"``)."""
    path = path.absolute()
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = _open_locked(path)
    if fd is None:
        return held_by(path) or "another invocation"
    holder = _unlocked_holder(_read(fd))
    if holder is not None:
        os.close(fd)
        return holder
    os.ftruncate(fd, 0)
    os.lseek(fd, 0, os.SEEK_SET)
    os.write(fd, _me().encode())
    _HELD[path] = fd
    return None


def release(path: Path) -> None:
    """Drop this process's claim ``path``: the file is removed, then its lock; another's claim is left alone."""
    fd = _HELD.pop(path.absolute(), None)
    if fd is None:
        return
    path.unlink(missing_ok=True)  # while locked: whoever opens it next locks a fresh file
    os.close(fd)
