"""Errors of the real-target and numeric-mode layers.

Why subclasses of `codegen.errors.UserError` (the toolkit's ToolkitError): the CLI prints those as
one line with exit 2; a missing cross compiler, a failed build or an activation a numeric mode
cannot do exactly is that kind of error.
"""

from __future__ import annotations

from codegen.errors import UserError


class TargetError(UserError):
    """A target could not be built or run (compiler missing, build failed, emulator fault)."""


class UnsupportedError(UserError):
    """A network cannot be expressed exactly in the requested numeric mode (message says "unsupported")."""
