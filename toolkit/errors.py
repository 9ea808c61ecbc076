"""User-facing errors, shared by every stage so the CLI can print them as one clean line."""


class ToolkitError(Exception):
    """An error the user can act on: printed as one line, exit status 2, no traceback."""
