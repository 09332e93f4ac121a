"""Errors of the trial database; each message names the trial id and the problem."""

from __future__ import annotations

import errno

from lumenforce.errors import LumenForceError


class StorageError(LumenForceError):
    """The database cannot do what was asked (unreachable, not migrated, a failed commit)."""


class TrialNotFound(StorageError, LookupError):
    """No trial with that id."""


class TrialStateError(StorageError):
    """The trial is not in a state that allows the action (e.g. start a stopped trial)."""


class TrialValueError(StorageError, ValueError):
    """A value that is not acceptable for a trial (unknown target, text too long, bad table)."""


class UploadStorageError(StorageError):
    """A file the service must write cannot be (the disk is full: HTTP 507; another cause:
    503); the message names the file and the cause."""

    def __init__(self, message: str, full: bool) -> None:
        super().__init__(message)
        self.full = full

    @classmethod
    def of(cls, exc: OSError, what: str) -> UploadStorageError:
        full = exc.errno in (errno.ENOSPC, errno.EDQUOT)
        cause = "the disk is full" if full else (exc.strerror or str(exc))
        return cls(f"{what}: cannot be written ({cause}); nothing was changed", full)
