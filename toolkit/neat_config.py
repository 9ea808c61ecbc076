"""neat-python configuration files: the shipped per-scenario INI files and the few items a run rewrites.

Each scenario ships one *complete* neat-python 2.x file in `toolkit/configs/<scenario>.ini` that loads
as it is. A run changes only what the command line decides (`num_inputs` from the sensor layout,
`pop_size` from `--pop`), and it does so by rewriting those lines in the text rather than by
re-serialising a parsed config: comments and order survive, so the text stored beside the results
and inside the champion bundle is the shipped file plus a visible, minimal diff. That text, not a
path, is the experiment's record (neat-python's `Config` wants a filename, hence `config_from_text`).
"""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

import neat

from toolkit.errors import ToolkitError

CONFIG_DIR = Path(__file__).resolve().parent / "configs"

# Items a run may rewrite, with their section. Anything else is the shipped experiment.
# num_inputs follows the sensor layout, pop_size --pop, feed_forward --recurrent and num_hidden
# --hidden, the aggregation items --aggregations (toolkit.features).
_REWRITABLE = {
    "num_inputs": "DefaultGenome",
    "pop_size": "NEAT",
    "feed_forward": "DefaultGenome",
    "num_hidden": "DefaultGenome",
    "aggregation_options": "DefaultGenome",
    "aggregation_mutate_rate": "DefaultGenome",
    "activation_options": "DefaultGenome",
    "bias_mutate_power": "DefaultGenome",
    "bias_replace_rate": "DefaultGenome",
    "weight_mutate_power": "DefaultGenome",
    "weight_replace_rate": "DefaultGenome",
    "initial_connection": "DefaultGenome",
}


def available_scenarios() -> list[str]:
    """Scenarios that ship a config, for argparse `choices` and error messages."""
    return sorted(p.stem for p in CONFIG_DIR.glob("*.ini"))


def scenario_config_path(scenario: str) -> Path:
    """Path of the shipped config for `scenario`; a clear error if the scenario has none."""
    path = CONFIG_DIR / f"{scenario}.ini"
    if not path.is_file():
        raise ToolkitError(
            f"no neat-python config for scenario {scenario!r} (shipped: {', '.join(available_scenarios())})"
        )
    return path


def set_items(text: str, items: dict[str, object]) -> str:
    """Return `text` with `key = value` lines replaced in their sections (only keys in `_REWRITABLE`).

    Textual on purpose (see module docstring). Every key must occur exactly once in its section, so a
    typo or a renamed item fails loudly instead of silently leaving the shipped value in place.
    """
    lines = text.splitlines(keepends=True)
    for key, value in items.items():
        if key not in _REWRITABLE:
            raise ValueError(f"{key!r} is not a run-time item; edit the shipped config instead")
        section = _REWRITABLE[key]
        current = None
        hits = 0
        pattern = re.compile(rf"^(\s*{re.escape(key)}\s*[=:]\s*)(.*?)(\s*)$")
        for i, line in enumerate(lines):
            header = re.match(r"^\s*\[([^\]]+)\]", line)
            if header:
                current = header.group(1).strip()
                continue
            if current != section:
                continue
            m = pattern.match(line.rstrip("\n"))
            if m:
                newline = "\n" if line.endswith("\n") else ""
                lines[i] = f"{m.group(1)}{_format_value(value)}{newline}"
                hits += 1
        if hits != 1:
            raise ValueError(f"config item [{section}] {key} found {hits} times, expected once")
    return "".join(lines)


def _format_value(value: object) -> str:
    if isinstance(value, bool):
        return "True" if value else "False"
    return str(value)


def render_config(scenario: str, num_inputs: int, pop_size: int | None = None) -> str:
    """The exact config text a run uses: the shipped file with the layout width (and --pop) filled in.

    The result is validated by loading it in neat-python, so a run never starts on a config that
    would only fail later (or inside a worker process).
    """
    if num_inputs < 1:
        raise ToolkitError(f"num_inputs must be positive, got {num_inputs}")
    items: dict[str, object] = {"num_inputs": int(num_inputs)}
    if pop_size is not None:
        if pop_size < 2:
            raise ToolkitError(f"--pop must be at least 2, got {pop_size}")
        items["pop_size"] = int(pop_size)
    text = set_items(scenario_config_path(scenario).read_text(), items)
    config_from_text(text)
    return text


def config_from_text(text: str) -> neat.Config:
    """Build a `neat.Config` (DefaultGenome, DefaultReproduction, DefaultSpeciesSet, DefaultStagnation).

    neat-python only reads configs from files, so the text goes through a private temporary file.
    Any parse error becomes a `ToolkitError` naming the problem, not a traceback from configparser.
    """
    fd, tmp = tempfile.mkstemp(prefix="neat-config-", suffix=".ini")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        return neat.Config(
            neat.DefaultGenome,
            neat.DefaultReproduction,
            neat.DefaultSpeciesSet,
            neat.DefaultStagnation,
            tmp,
        )
    except ToolkitError:
        raise
    except Exception as exc:  # configparser, neat's RuntimeError/NameError/AssertionError
        raise ToolkitError(f"invalid neat-python config: {exc}") from exc
    finally:
        os.unlink(tmp)
