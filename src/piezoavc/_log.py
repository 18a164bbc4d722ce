"""Logging of the package: one ``piezoavc`` logger tree, configured only by the CLI.

Library code logs through ``logging.getLogger(__name__)`` and never configures handlers (a
:class:`logging.NullHandler` on the ``piezoavc`` logger keeps an unconfigured application
silent, as the logging HOWTO asks of libraries).  The ``piezoavc`` command calls
:func:`configure_cli_logging` from its root callback: warnings by default, ``-v`` info,
``-vv`` debug, ``-q`` errors only; messages go to stderr as ``LEVEL name: message``.
"""

from __future__ import annotations

import logging
import sys

__all__ = ["LOGGER_NAME", "configure_cli_logging", "level_for"]

LOGGER_NAME = "piezoavc"
logging.getLogger(LOGGER_NAME).addHandler(logging.NullHandler())

_HANDLER_FLAG = "_piezoavc_cli_handler"


def level_for(verbose: int, quiet: bool) -> int:
    """The logging level for ``-v`` repeated ``verbose`` times, or ``-q``."""
    if quiet:
        return logging.ERROR
    return {0: logging.WARNING, 1: logging.INFO}.get(verbose, logging.DEBUG)


def configure_cli_logging(verbose: int = 0, quiet: bool = False) -> logging.Logger:
    """Attach one stderr handler to the ``piezoavc`` logger at the level of ``-v``/``-q``.

    Idempotent: a second call replaces the handler of the first (so repeated in-process CLI
    invocations, as in tests, do not stack handlers).  The stream is looked up at each message
    (``sys.stderr`` may be replaced by a test runner between calls).
    """
    logger = logging.getLogger(LOGGER_NAME)
    for h in list(logger.handlers):
        if getattr(h, _HANDLER_FLAG, False):
            logger.removeHandler(h)
    handler = _StderrHandler()
    setattr(handler, _HANDLER_FLAG, True)
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    logger.addHandler(handler)
    logger.setLevel(level_for(verbose, quiet))
    return logger


class _StderrHandler(logging.StreamHandler):
    """A stream handler bound to whatever ``sys.stderr`` is when a record is emitted."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property  # type: ignore[override]
    def stream(self):  # noqa: D102
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass
