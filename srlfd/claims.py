"""Claim files: two invocations of one pipeline on the same runs folder share its jobs instead of both running them.

A job is claimed by creating its claim file exclusively (``O_CREAT | O_EXCL``: atomic on a local disk and on NFS
v3+), holding ``"{host} {pid}"``. Another invocation that finds the file skips the job. A claim left by a process
that is gone (same host, pid not alive: a killed run) is taken over; a claim of another host is trusted, and the
message names the file to delete if that host's run is gone too.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

__all__ = ["claim", "held_by", "release"]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        pass
    return True


def _me() -> str:
    return f"{socket.gethostname()} {os.getpid()}"


def held_by(path: Path) -> str | None:
    """Who holds claim ``path`` (``"host pid"``), or ``None`` when nobody does (no file, or a dead process's)."""
    try:
        holder = path.read_text().strip()
    except FileNotFoundError:
        return None
    host, _, pid = holder.partition(" ")
    if host == socket.gethostname() and pid.isdigit() and not _alive(int(pid)):
        return None
    return holder or "another invocation"  # empty: its holder is writing it right now


def claim(path: Path) -> str | None:
    """Claim ``path`` for this process. Returns ``None`` when claimed, else who holds it (``"host pid"``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    for _ in range(3):  # a stale claim is removed and the exclusive create tried again
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            holder = held_by(path)
            if holder is not None:
                return holder
            path.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "w") as f:
            f.write(_me())
        return None
    return held_by(path) or "another invocation"


def release(path: Path) -> None:
    """Drop this process's claim ``path`` (a claim another process took over is left alone)."""
    try:
        if path.read_text().strip() == _me():
            path.unlink()
    except FileNotFoundError:
        pass
