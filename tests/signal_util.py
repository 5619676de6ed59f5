"""Start a child as a terminal would, so a test's SIGINT reaches it as a user's Ctrl-C."""

import signal


def sigint_as_in_a_terminal() -> None:
    """``preexec_fn``: default SIGINT disposition in the child (a background runner may have it ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
