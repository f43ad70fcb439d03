"""User-facing errors.

Every error a user can cause by bad input is a :class:`SkinrenderError` whose
message says what went wrong *and what to do*.  The command line prints the
message (no traceback) and exits with status 2.
"""


class SkinrenderError(Exception):
    """Bad input or environment; the message is meant for the user."""


class NoFaceError(SkinrenderError):
    """No face was found where one is needed.

    ``what`` says where none was found, ``hint`` what to do; the message is ``"what; hint"``.  A command
    replaces the hint with one naming its own options (:meth:`with_hint`), so that no message suggests an
    option the command does not have.
    """

    def __init__(self, what: str, hint: str | None = None):
        super().__init__(f"{what}; {hint}" if hint else what)
        self.what = what
        self.hint = hint

    def with_hint(self, hint: str) -> "NoFaceError":
        """The same finding with another ``hint``."""
        return NoFaceError(self.what, hint)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM) during work that keeps what it completed and can resume; the message says how.

    The command line prints the message and exits with status 130.
    """

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message
