"""The one exception type that means "the user's input is wrong" (exit code 2, one line, no trace), and
the one-line reasons of failures that are the machine's rather than the program's."""
from __future__ import annotations


class UserError(Exception):
    """Bad input or config. The message is one line naming the file, row or key at fault."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))  # always one line


def one_line(e: BaseException) -> str:
    """``e`` as one line: a UserError's own message, else its type and message."""
    text = " ".join(str(e).split())
    return text if isinstance(e, UserError) else f"{type(e).__name__}: {text}" if text else type(e).__name__


def environment_problem(e: BaseException) -> bool:
    """True when ``e`` is the machine's problem, not a bug: a missing program or file (FileNotFoundError, e.g.
    a program not on the PATH), a missing library (ImportError), a full disk or quota, a read-only or vanished
    folder, no permission (OSError), or no memory (MemoryError). Its traceback helps no user; its line does."""
    return isinstance(e, (OSError, ImportError, MemoryError))
