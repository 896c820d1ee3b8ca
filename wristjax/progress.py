"""Progress reporting: one idiom for every long job (fit, sweeps, studies) and the CLI.

A long job takes ``progress``: a callable ``progress(message: str)``, or None for the default,
:func:`report`, which logs at INFO level on the ``"wristjax"`` logger (silent unless the
application configures logging; the CLI calls :func:`enable_console`).  ``False`` silences a job.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

__all__ = ["Progress", "LOGGER", "report", "reporter", "enable_console"]

#: the type of a progress callback
Progress = Callable[[str], None]
#: the library's logger
LOGGER = logging.getLogger("wristjax")


def report(message: str) -> None:
    """The default progress callback: ``message`` at INFO level on :data:`LOGGER`."""
    LOGGER.info(message)


def _silent(message: str) -> None:
    return None


def reporter(progress) -> Progress:
    """The callback a job uses: ``progress`` itself if callable, :func:`report` for None or True,
    a no-op for False."""
    if callable(progress):
        return progress
    if progress is None or progress is True:
        return report
    if progress is False:
        return _silent
    raise ValueError(f"progress must be a callable (message: str), None, True or False, got {progress!r}")


class _ConsoleHandler(logging.Handler):
    """Prints each record to the current ``sys.stdout`` (so captured output sees it)."""

    def emit(self, record):
        print(self.format(record), flush=True)


def enable_console(prefix: str = "[wristjax] ") -> None:
    """Show the library's progress messages on stdout (idempotent; used by the CLI)."""
    if any(isinstance(h, _ConsoleHandler) for h in LOGGER.handlers):
        return
    h = _ConsoleHandler()
    h.setFormatter(logging.Formatter(prefix + "%(message)s"))
    LOGGER.addHandler(h)
    LOGGER.setLevel(logging.INFO)
    LOGGER.propagate = False
