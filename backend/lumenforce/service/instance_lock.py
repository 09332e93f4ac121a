"""One `lumenforce serve` per data folder: an OS-level lock (fcntl.flock) on
data_dir/lumenforce.lock, taken before anything else in the folder is touched and held for
the life of the process (the OS releases it when the process dies, kill -9 included).

The holder's pid, address and start time are kept beside it in lumenforce.lock.json, so a
second service refused the folder can say who has it. Crash leftovers (trials left
recording) are marked only by the holder.
"""

from __future__ import annotations

import fcntl
import json
import os
import time
from pathlib import Path
from typing import Any

from lumenforce.errors import LumenForceError

LOCK_FILE = "lumenforce.lock"
HOLDER_FILE = "lumenforce.lock.json"


class DataDirError(LumenForceError):
    """The data folder cannot be used (not creatable, not writable)."""


class DataDirInUse(DataDirError):
    """Another service holds the data folder; the message names it."""


class DataDirLock:
    """The lock of one data folder (see the module docstring)."""

    def __init__(self, data_dir: Path) -> None:
        self.data_dir = Path(data_dir)
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def holder(self) -> dict[str, Any]:
        """What the holder wrote about itself ({} when unknown)."""
        try:
            data = json.loads((self.data_dir / HOLDER_FILE).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {}
        return data if isinstance(data, dict) else {}

    def acquire(self, host: str, port: int) -> None:
        """Take the lock (DataDirInUse naming the holder when another process has it)."""
        if self._fd is not None:
            return
        try:
            self.data_dir.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.data_dir / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o600)
        except OSError as exc:
            raise DataDirError(f"data_dir {self.data_dir}: cannot be used "
                               f"({exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            info = self.holder()
            who = (f"pid {info.get('pid', '?')} on {info.get('host', '?')}:"
                   f"{info.get('port', '?')} since {info.get('started', '?')}") if info else \
                "another process"
            raise DataDirInUse(f"data_dir {self.data_dir} is in use by lumenforce serve "
                               f"({who}); stop it or give this one another data_dir") from None
        self._fd = fd
        holder = {"pid": os.getpid(), "host": host, "port": port,
                  "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        try:
            path = self.data_dir / HOLDER_FILE
            tmp = path.with_suffix(".tmp")
            tmp.write_text(json.dumps(holder), encoding="utf-8")
            os.chmod(tmp, 0o600)
            tmp.replace(path)
        except OSError as exc:
            self.release()
            raise DataDirError(f"data_dir {self.data_dir}: not writable "
                               f"({exc.strerror or exc})") from None

    def release(self) -> None:
        """Let go of the folder (idempotent)."""
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            (self.data_dir / HOLDER_FILE).unlink(missing_ok=True)
        except OSError:
            pass  # a read-only folder: the next holder overwrites it
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
