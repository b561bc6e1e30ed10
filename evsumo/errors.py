"""The one exception type users see: a readable message, exit code 2 at the CLI."""


class EvsumoError(Exception):
    """Bad input or an impossible scenario; the message names the problem."""
