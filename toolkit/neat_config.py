"""neat-python configuration files: the shipped per-scenario INI files and the items a run rewrites.

Each scenario ships one *complete* neat-python 2.x file in `toolkit/configs/<scenario>.ini` that loads
as it is. A run changes only what its spec decides (`num_inputs` from the sensor layout, `pop_size`
from `run.pop`, and any item the spec's `neat` table overrides), and it does so by rewriting those
lines in the text rather than by re-serialising a parsed config: comments and order survive, so the
text stored beside the results and inside the champion bundle is the shipped file plus a visible,
minimal diff. That text, not a path, is the experiment's record (neat-python's `Config` wants a
filename, hence `config_from_text`). The shipped file is also the declaration of what may be
overridden: an item it does not have is refused.

`make_network` lives here (not in toolkit.bundle) because the evaluators, lockstep and the native
network need neat-python's phenotype without the bundle format.
"""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path
from typing import Any

import neat

from toolkit.errors import ToolkitError

CONFIG_DIR = Path(__file__).resolve().parent / "configs"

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
    """Return `text` with `key = value` lines replaced, each in the one section that has it.

    Textual on purpose (see module docstring). Every key must occur exactly once in the text, so a
    typo or a renamed item fails loudly instead of silently leaving the shipped value in place.
    """
    sections: dict[str, dict[str, object]] = {}
    found = ini_items(text)
    for key, value in items.items():
        owners = [s for (s, k) in found if k == key]
        if len(owners) != 1:
            raise ValueError(f"config item {key!r} found {len(owners)} times, expected once")
        sections.setdefault(owners[0], {})[key] = value
    return set_section_items(text, sections)


def set_section_items(text: str, overrides: dict[str, dict[str, object]]) -> str:
    """Return `text` with `{section: {item: value}}` rewritten; an item the text lacks is an error."""
    lines = text.splitlines(keepends=True)
    for section, items in overrides.items():
        for key, value in items.items():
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


def ini_items(text: str) -> dict[tuple[str, str], str]:
    """{(section, item): value text} of an INI text, in file order (comments and blanks skipped)."""
    out: dict[tuple[str, str], str] = {}
    current = None
    for line in text.splitlines():
        header = re.match(r"^\s*\[([^\]]+)\]", line)
        if header:
            current = header.group(1).strip()
            continue
        m = re.match(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*[=:]\s*(.*?)\s*$", line)
        if current is not None and m and not line.lstrip().startswith(("#", ";")):
            out[(current, m.group(1))] = m.group(2)
    return out


def _format_value(value: object) -> str:
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, list | tuple):
        return " ".join(_format_value(v) for v in value)
    return str(value)


def render_config(scenario: str, num_inputs: int, pop_size: int | None = None,
                  overrides: dict[str, dict[str, object]] | None = None) -> str:
    """The exact config text a run uses: the shipped file with the layout width, the population size
    and the spec's `neat` overrides (`{section: {item: value}}`) filled in.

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
    if overrides:
        try:
            text = set_section_items(text, overrides)
        except ValueError as exc:
            shipped = sorted({s for s, _ in ini_items(text)})
            raise ToolkitError(f"neat: {exc}: not an item of the shipped {scenario}.ini "
                               f"(its sections: {', '.join(shipped)})") from None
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


def make_network(genome: neat.DefaultGenome, config: neat.Config) -> Any:
    """neat-python's own network for `genome`: the arithmetic every compiled target must reproduce."""
    if config.genome_config.feed_forward:
        return neat.nn.FeedForwardNetwork.create(genome, config)
    return neat.nn.RecurrentNetwork.create(genome, config)
