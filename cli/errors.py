"""How a command fails: one line on stderr, ``handloop COMMAND: what: why``, and an exit code.

Commands do not print their own errors: they raise, and :func:`handloop.cli.main` turns what
they raise into one line.

- :class:`UsageError` (and argparse's own complaints): the command line cannot be run as given;
  exit code 2.
- The project's own errors (any exception class defined in a ``handloop`` module, such as
  ``SceneError``, ``LibraryError``, ``TreeError``, ``DemonstrationError``) and the operating
  system's (``OSError``: a missing file, a folder that does not exist): the input was refused;
  exit code 1. Their message already says what was refused and why.
- Anything else is a bug in handloop: one line naming the exception, and a pointer to
  ``--debug``, which prints the traceback.
"""

from __future__ import annotations

import argparse

USAGE_EXIT = 2
REFUSED_EXIT = 1


class UsageError(Exception):
    """A command line that cannot be run as given (exit code 2)."""


class CommandError(Exception):
    """A command's own refusal that no lower layer raised, ``what: why`` (exit code 1)."""


class Parser(argparse.ArgumentParser):
    """An argument parser that raises :class:`UsageError` instead of printing usage and exiting."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f"{message} (see {self.prog} --help)")


def is_refusal(error: BaseException) -> bool:
    """True for the project's own errors and the operating system's; False for a bug."""
    if isinstance(error, (OSError, CommandError)):
        return True
    return any(cls.__module__.startswith("handloop.") for cls in type(error).__mro__)


def one_line(error: BaseException) -> str:
    """The error's message on one line (an ``OSError`` as ``FILE: reason``)."""
    if isinstance(error, OSError) and error.filename is not None and error.strerror:
        text = f"{error.filename}: {error.strerror}"
    else:
        text = str(error) or type(error).__name__
    return "; ".join(line.strip() for line in text.splitlines() if line.strip())
