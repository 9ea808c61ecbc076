"""User-facing errors, shared by every stage so the CLI can print them as one clean line.

`ToolkitError` is `codegen.errors.UserError` under the toolkit's name: the stages below the command
layer (codegen, hil) raise the same class without importing toolkit.
"""

from codegen.errors import UserError as ToolkitError

__all__ = ["ToolkitError"]
