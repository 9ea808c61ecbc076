"""The one error base every stage raises for mistakes a user can act on.

Why it lives here: codegen, hil and toolkit all report user errors (a bad file, a missing cross
compiler, an impossible option) that the `toolkit` command prints as one line with exit status 2.
codegen is the lowest stage that has such errors and imports no other stage, so the base is
defined here; `toolkit.errors.ToolkitError` is this class under its toolkit name, and hil raises
it too, so none of them imports the command layer to report a user error.
"""

from __future__ import annotations

__all__ = ["UserError"]


class UserError(Exception):
    """An error the user can act on: printed as one line, exit status 2, no traceback."""
