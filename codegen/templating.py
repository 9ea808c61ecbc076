"""The one Jinja2 environment factory for everything rendered from ``firmware_templates/``.

Why one: the genome compiler, the numeric modes, board projects and the SITL firmware all render
firmware from the same template tree, and all of it must fail on a missing variable
(StrictUndefined) rather than emit an empty string into C. The firmware templates under
``firmware/`` were written without block trimming, so that is a parameter, not a second copy.

Strings from files reach templates only through the escaping filters of ``codegen.text``
(``| c_comment``, ``| c_string``, ``| py_string``, ``| dbc_string``, ...). As a second line of
defence every interpolated value passes ``_finalize``, which refuses control characters (other than
newline and tab) and non-ASCII text: a template that forgets its filter fails at render time
instead of writing a raw line break or a look-alike character into firmware.
"""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path

import jinja2

from codegen.text import FILTERS

TEMPLATE_ROOT = Path(__file__).resolve().parents[1] / "firmware_templates"


class UnsafeTemplateValue(ValueError):
    """A value interpolated into generated text held characters no generated file may contain."""


_UNSAFE = re.compile(r"[^\x20-\x7e\n\t]")


def _finalize(value: object) -> object:
    if isinstance(value, str):
        bad = _UNSAFE.search(value)
        if bad:
            raise UnsafeTemplateValue(
                f"refusing to write {bad.group()!r} into generated text (in {value[:60]!r}); "
                "strings from files must go through a codegen.text filter")
    return value


@cache
def environment(subdir: str = "", trim_blocks: bool = True) -> jinja2.Environment:
    """The environment rooted at ``firmware_templates/<subdir>`` (cached per arguments)."""
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(TEMPLATE_ROOT / subdir)),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=trim_blocks,
        lstrip_blocks=trim_blocks,
        autoescape=False,
        finalize=_finalize,
    )
    env.filters.update(FILTERS)
    return env


def render(template: str, **context: object) -> str:
    """Render ``template`` (path relative to ``firmware_templates/``)."""
    return environment().get_template(template).render(**context)
