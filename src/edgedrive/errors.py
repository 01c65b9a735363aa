"""The project's error for bad input, as against a bug.

:class:`UserError` says the input (a file, a flag, a config value, a model) is wrong, and its
message names the input, the field and what was expected: the command prints the message
and exits non-zero, with no traceback. Any other exception that reaches the command is a
bug, and shows its traceback. UserError is a ValueError, so ``except ValueError`` callers
keep working.
"""

from __future__ import annotations


class UserError(ValueError):
    """The input is wrong; the message says which input, which field and what was expected."""
