"""Errors and warnings meant for the person running vppsim, not for a developer.

A :class:`UserError` is something the user can fix (a bad study file, a missing result, an unknown backend);
its message is a complete, self-explaining paragraph. The CLI prints it without a traceback and exits with
code 2. Anything else escaping a command is a bug and keeps its traceback.

This module imports nothing, so every layer (``spec`` included, which otherwise imports nothing of ours) may
derive its errors from it.
"""


class UserError(Exception):
    """A problem the user can fix; ``str(error)`` is the full explanation, including what to do."""


class UserWarningMessage(UserWarning):
    """A warning addressed to the user; the CLI prints its message as a plain paragraph on stderr."""
