"""What the soak reads of a live process from ``/proc`` (Linux): RSS, open files, its
children, and the sizes of files (also the deleted ones a process still holds open, such
as the spool of :mod:`common.spool`)."""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ProcSample", "children", "file_size", "proc_sample", "rss_by_kind"]


@dataclass(frozen=True)
class ProcSample:
    """One process at one instant."""

    pid: int
    rss_mb: float
    fds: int
    threads: int
    deleted_open_bytes: int  # files it holds open that are unlinked (temporary spools)
    cpu_s: float  # user + system CPU time so far


def _status_field(pid: int, name: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(name + ":"):
            return int(line.split()[1])
    raise KeyError(f"/proc/{pid}/status has no {name}")


def proc_sample(pid: int) -> ProcSample | None:
    """RSS (VmRSS), open file descriptors, threads and the bytes of open deleted files of
    ``pid``; None when it has gone."""
    try:
        rss_kb = _status_field(pid, "VmRSS")
        threads = _status_field(pid, "Threads")
        fd_dir = Path(f"/proc/{pid}/fd")
        fds = list(fd_dir.iterdir())
    except (OSError, KeyError):
        return None
    try:
        stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        cpu_s = (int(stat[11]) + int(stat[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None
    deleted = 0
    for fd in fds:
        with contextlib.suppress(OSError):
            if os.readlink(fd).endswith(" (deleted)"):
                deleted += os.stat(fd).st_size
    return ProcSample(pid, rss_kb / 1024.0, len(fds), threads, deleted, cpu_s)


def rss_by_kind(pid: int) -> dict[str, float] | None:
    """RSS (MB) by kind of mapping (``/proc/PID/smaps``): ``heap`` (the brk heap, glibc's
    main arena), ``anon`` (anonymous maps: thread arenas, Python's object arenas, large
    arrays), ``file`` (libraries and mapped files) and ``other`` (stack, vdso…); None
    when it has gone. Growth in ``heap``/``anon`` with a flat Python heap is allocator
    fragmentation or memory outside Python's allocator."""
    out = {"heap": 0, "anon": 0, "file": 0, "other": 0}
    kind = "other"
    try:
        text = Path(f"/proc/{pid}/smaps").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        head = line.split(maxsplit=6)
        if len(head) >= 5 and "-" in head[0] and not head[0].endswith(":"):
            name = head[5] if len(head) > 5 else ""
            kind = ("heap" if name == "[heap]" else "anon" if name == "" else
                    "file" if name.startswith("/") else "other")
        elif line.startswith("Rss:"):
            out[kind] += int(line.split()[1])
    return {k: round(v / 1024.0, 2) for k, v in out.items()}


def children(pid: int) -> list[int]:
    """The direct children of ``pid`` (every thread's ``children`` list)."""
    out: list[int] = []
    with contextlib.suppress(OSError):
        for task in Path(f"/proc/{pid}/task").iterdir():
            with contextlib.suppress(OSError):
                out += [int(c) for c in (task / "children").read_text().split()]
    return sorted(set(out))


def cmdline(pid: int) -> str:
    """The command line of ``pid``, space-separated ('' when it has gone)."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(
            errors="replace").strip()
    except OSError:
        return ""


def file_size(path: str | Path) -> int | None:
    """Bytes of ``path``, None while it does not exist."""
    try:
        return Path(path).stat().st_size
    except OSError:
        return None
