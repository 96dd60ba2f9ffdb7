"""One writer per store: `DIR/sweep.lock` names the process that writes the store.

The lock file is written complete under a temporary name and linked to its final name
(`os.link` fails where the name exists), so taking the lock is atomic and a lock file is never
half written. A lock whose holder is gone (same host and boot, and its process no longer runs:
the pid is dead or now belongs to a process started later) is taken over with a
`SweepStoreWarning`; any other lock refuses the second writer at once.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import socket
import uuid
import warnings
from collections.abc import Iterator
from pathlib import Path

from ._errors import SweepStoreError, SweepStoreWarning

LOCK_NAME = "sweep.lock"
_BOOT_ID = Path("/proc/sys/kernel/random/boot_id")  # Linux: changes at every boot


def _boot_id() -> str | None:
    try:
        return _BOOT_ID.read_text().strip()
    except OSError:
        return None


def _start_ticks(pid: int) -> int | None:
    """When process `pid` started (clock ticks since boot, Linux), None where unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        return int(stat[stat.rindex(")") + 2 :].split()[19])  # field 22, after the name
    except (OSError, ValueError, IndexError):
        return None


def _me() -> dict:
    pid = os.getpid()
    return {
        "pid": pid,
        "host": socket.gethostname(),
        "since": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "boot_id": _boot_id(),
        "start_ticks": _start_ticks(pid),
        "token": uuid.uuid4().hex,
    }


def _alive(holder: dict) -> bool | None:
    """Whether the lock's holder still runs; None where this process cannot tell (another
    host)."""
    if holder.get("host") != socket.gethostname():
        return None
    boot = _boot_id()
    if boot is not None and holder.get("boot_id") not in (None, boot):
        return False  # the machine rebooted since
    pid = holder.get("pid")
    if not isinstance(pid, int) or pid <= 0:
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # runs, as another user
    started = _start_ticks(pid)
    if started is not None and holder.get("start_ticks") not in (None, started):
        return False  # the pid now belongs to another process
    return True


def _read(lock: Path) -> dict | None:
    try:
        holder = json.loads(lock.read_text())
    except (OSError, ValueError):
        return None
    return holder if isinstance(holder, dict) else None


def _describe(holder: dict) -> str:
    return f"pid {holder.get('pid')} on host {holder.get('host')!r}, since {holder.get('since')}"


def _refusal(lock: Path, holder: dict | None) -> SweepStoreError:
    store = os.fspath(lock.parent)
    if holder is None:
        who = f"an unreadable lock file {os.fspath(lock)!r}"
    else:
        who = f"another sweep ({_describe(holder)})"
    return SweepStoreError(
        f"store {store!r} is being written by {who}; one sweep writes a store at a time: wait "
        f"for it to end, or use another directory (if no sweep is running any more, delete "
        f"{os.fspath(lock)!r})"
    )


def _link(lock: Path, me: dict) -> bool:
    """Create `lock` holding `me`, atomically; False where it exists."""
    tmp = lock.with_name(f".{LOCK_NAME}.{me['token']}.tmp")
    try:
        tmp.write_text(json.dumps(me))
        os.link(tmp, lock)
        return True
    except FileExistsError:
        return False
    finally:
        tmp.unlink(missing_ok=True)


def _take_over(lock: Path, stale: dict, me: dict) -> bool:
    """Move the stale lock `stale` aside; False where the lock there is no longer it."""
    aside = lock.with_name(f".{LOCK_NAME}.{me['token']}.stale")
    try:
        os.rename(lock, aside)
    except FileNotFoundError:
        return False  # another process took it over first
    moved = _read(aside)
    if moved is None or moved.get("token") != stale.get("token"):
        # A live lock replaced the stale one meanwhile: put it back.
        with contextlib.suppress(OSError):
            os.link(aside, lock)
        aside.unlink(missing_ok=True)
        return False
    aside.unlink(missing_ok=True)
    warnings.warn(
        f"store {os.fspath(lock.parent)!r}: took over the lock of a sweep that is no longer "
        f"running ({_describe(stale)}); resuming it",
        SweepStoreWarning,
        stacklevel=4,
    )
    return True


def acquire(directory: Path) -> dict:
    """Take the store's lock (creating the directory), or raise `SweepStoreError` naming its
    holder. Returns this process's lock record, for `release`."""
    if directory.exists() and not directory.is_dir():
        raise SweepStoreError(f"store {os.fspath(directory)!r} exists and is not a directory")
    directory.mkdir(parents=True, exist_ok=True)
    lock, me = directory / LOCK_NAME, _me()
    for _ in range(3):
        if _link(lock, me):
            return me
        holder = _read(lock)
        if holder is None or _alive(holder) is not False:
            raise _refusal(lock, holder)
        _take_over(lock, holder, me)
    raise _refusal(lock, _read(lock))


def release(directory: Path, me: dict) -> None:
    """Remove the lock if it is still this process's."""
    lock = directory / LOCK_NAME
    holder = _read(lock)
    if holder is not None and holder.get("token") == me["token"]:
        lock.unlink(missing_ok=True)


@contextlib.contextmanager
def store_lock(directory: Path) -> Iterator[None]:
    """Hold the store's lock for the block, released on any exit."""
    me = acquire(directory)
    try:
        yield
    finally:
        release(directory, me)


def is_lock_file(name: str) -> bool:
    """Whether a file name in a store is the lock or one of its temporary files."""
    return name == LOCK_NAME or name.startswith(f".{LOCK_NAME}.")
