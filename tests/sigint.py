"""For the tests that send SIGINT (Ctrl-C) to a child process: the child starts with SIGINT's default action.

A shell starts a background job (``cmd &``) with SIGINT ignored, its children inherit that, and a Python started
with SIGINT ignored installs no KeyboardInterrupt handler: a Ctrl-C test run from such a job would see its child
ignore the signal. ``preexec_fn=default_sigint`` gives the child the action a terminal's Ctrl-C meets."""

from __future__ import annotations

import signal


def default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)
