"""The one exception type that means "the user's input is wrong" (exit code 2, one line, no trace)."""


class UserError(Exception):
    """Bad input or config. The message is one line naming the file, row or key at fault."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))  # always one line
