"""Errors of the trial database; each message names the trial id and the problem."""

from __future__ import annotations

from lumenforce.errors import LumenForceError


class StorageError(LumenForceError):
    """The database cannot do what was asked (unreachable, not migrated, a failed commit)."""


class TrialNotFound(StorageError, LookupError):
    """No trial with that id."""


class TrialStateError(StorageError):
    """The trial is not in a state that allows the action (e.g. start a stopped trial)."""


class TrialValueError(StorageError, ValueError):
    """A value that is not acceptable for a trial (unknown target, text too long, bad table)."""
