"""Jinja2 environment for the numerics templates (``firmware_templates/numerics``, ``boards``).

Why a separate environment: the numeric-mode renderers own their templates and must not depend on
the genome compiler's environment; StrictUndefined makes a missing variable an error, not an
empty string in firmware.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import jinja2

TEMPLATE_ROOT = Path(__file__).resolve().parents[2] / "firmware_templates"


@lru_cache(maxsize=1)
def environment() -> jinja2.Environment:
    """The shared environment rooted at ``firmware_templates/``."""
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(TEMPLATE_ROOT)),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
        autoescape=False,
    )


def render(template: str, **context: object) -> str:
    """Render ``template`` (path relative to ``firmware_templates/``)."""
    return environment().get_template(template).render(**context)
