"""User-facing errors: one clear line, no traceback, at the CLI boundary."""


class TrailnavError(Exception):
    """An error whose message is meant for the user as-is (the CLI prints it on one line and exits 1)."""


class BadInputError(TrailnavError):
    """A file or message that cannot be used: corrupt image, truncated checkpoint, malformed folder."""


class Interrupted(TrailnavError):
    """Stopped by the user (Ctrl-C) or the system (SIGTERM) after saving what was done; exits 128 + the signal."""

    def __init__(self, message: str, signal_number: int):
        super().__init__(message)
        self.exit_code = 128 + signal_number
