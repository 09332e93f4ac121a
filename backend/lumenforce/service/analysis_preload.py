"""Imported once by the analysis processes' fork server (live_analysis.PRELOAD_MODULE): the
analysis with its libraries, and the solver's compiled kernels loaded (or compiled), so that
every analysis process forked from it starts in milliseconds, warm."""

from ..core.fem.kernels import warm_up
from . import live_analysis  # noqa: F401  (imported for the forked processes)

warm_up()
