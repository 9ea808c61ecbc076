"""The one Jinja2 environment factory for everything rendered from ``firmware_templates/``.

Why one: the genome compiler, the numeric modes, board projects and the SITL firmware all render
firmware from the same template tree, and all of it must fail on a missing variable
(StrictUndefined) rather than emit an empty string into C. The firmware templates under
``firmware/`` were written without block trimming, so that is a parameter, not a second copy.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import jinja2

TEMPLATE_ROOT = Path(__file__).resolve().parents[1] / "firmware_templates"


@cache
def environment(subdir: str = "", trim_blocks: bool = True) -> jinja2.Environment:
    """The environment rooted at ``firmware_templates/<subdir>`` (cached per arguments)."""
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(TEMPLATE_ROOT / subdir)),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=trim_blocks,
        lstrip_blocks=trim_blocks,
        autoescape=False,
    )


def render(template: str, **context: object) -> str:
    """Render ``template`` (path relative to ``firmware_templates/``)."""
    return environment().get_template(template).render(**context)
