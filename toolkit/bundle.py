"""The champion bundle: one file that carries everything needed to rebuild a controller.

A genome alone is not a controller: its meaning depends on the neat-python config it was evolved
under (activation set, number of inputs, feed-forward or not) and on the sensor layout that says
what each input is. The bundle keeps all three together with provenance (scenario, seed, command,
toolkit version), so `eval`, `export` and `verify` can never pair a genome with the wrong config.

Format (fixed in docs/contracts.md): a pickle, protocol 4, of a *plain dict* rather than of this
dataclass, so the file holds only builtins and neat-python genome/gene classes and can be read by
`toolkit.safe_pickle.safe_loads` (a restricted unpickler) instead of `pickle.loads`. Loading a
bundle therefore never runs code from the file. Writes are atomic (temporary file in the same
directory, then `os.replace`), because `toolkit evolve` rewrites the champion while it runs and an
interrupted write must leave the previous champion intact.
"""

from __future__ import annotations

import datetime as _dt
import os
import pickle
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import neat

from toolkit import __version__
from toolkit.errors import ToolkitError
from toolkit.neat_config import config_from_text, make_network
from toolkit.validation import (
    LIMITS,
    checked_scenario,
    checked_strings,
    checked_text,
    validate_genome,
    validate_layout,
)

__all__ = ["FORMAT", "FORMAT_VERSION", "ChampionBundle", "config_from_text", "make_network"]

FORMAT = "rover-toolkit-champion"
FORMAT_VERSION = 2  # 2 adds `spec`, the run's RunSpec record; version 1 still loads (spec derived once)
_READABLE_VERSIONS = (1, 2)
PICKLE_PROTOCOL = 4
_VERSION_RE = re.compile(r"[0-9A-Za-z.+_-]{1,40}\Z")

# key -> accepted types, in the contract's order.
_FIELDS: dict[str, tuple[type, ...]] = {
    "format": (str,),
    "format_version": (int,),
    "genome": (neat.DefaultGenome,),
    "config_text": (str,),
    "layout": (dict,),
    "scenario": (str,),
    "seed": (int,),
    "fitness": (float, int),
    "toolkit_version": (str,),
    "feed_forward": (bool,),
    "generations": (int,),
    "command": (str,),
    "created": (str,),
}
_V2_FIELDS: dict[str, tuple[type, ...]] = {"spec": (dict,)}  # toolkit.spec.RunSpec.to_dict()


def _now_iso() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


@dataclass
class ChampionBundle:
    """A champion genome with its exact config text, sensor layout and provenance."""

    genome: neat.DefaultGenome
    config_text: str
    layout: dict[str, Any]
    scenario: str
    seed: int
    fitness: float
    feed_forward: bool = True
    generations: int = 0
    command: str = ""
    toolkit_version: str = __version__
    created: str = field(default_factory=_now_iso)
    spec: dict[str, Any] | None = None  # the run's RunSpec record (toolkit.spec); None for a hand-made bundle

    @property
    def trained_max_time_s(self) -> float:
        """The episode length (s) the champion trained with: its spec's env.max_time, else the task limit.

        Evaluation and fine-tuning default to it, so a champion is judged on the task it learnt.
        """
        from toolkit.spec import scenario_max_time  # lazy: toolkit.spec reads sim's tables on use

        max_time = ((self.spec or {}).get("env") or {}).get("max_time")
        return float(max_time) if max_time is not None else scenario_max_time(self.scenario)

    # ---- format -------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The plain dict that is pickled (contract format); numbers normalised to builtins."""
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "genome": self.genome,
            "config_text": self.config_text,
            "layout": self.layout,
            "scenario": self.scenario,
            "seed": int(self.seed),
            "fitness": float(self.fitness),
            "toolkit_version": self.toolkit_version,
            "feed_forward": bool(self.feed_forward),
            "generations": int(self.generations),
            "command": self.command,
            "created": self.created,
            "spec": self.spec,
        }

    @classmethod
    def from_dict(cls, data: object, source: str = "bundle") -> ChampionBundle:
        """Validate a loaded dict and build the bundle; every problem is a one-line `ToolkitError`."""
        if not isinstance(data, dict):
            raise ToolkitError(f"{source}: not a champion bundle (a pickled {type(data).__name__}, not a dict)")
        if data.get("format") != FORMAT:
            raise ToolkitError(f"{source}: not a champion bundle (format {data.get('format')!r}, expected {FORMAT!r})")
        version = data.get("format_version")
        if version not in _READABLE_VERSIONS or isinstance(version, bool):
            raise ToolkitError(
                f"{source}: bundle format_version {version!r} is not supported "
                f"(this toolkit reads versions {', '.join(map(str, _READABLE_VERSIONS))})"
            )
        fields = {**_FIELDS, **_V2_FIELDS} if version >= 2 else _FIELDS
        missing = [k for k in fields if k not in data]
        if missing:
            raise ToolkitError(f"{source}: bundle is missing {', '.join(missing)}")
        for key, types in fields.items():
            if key == "spec" and data[key] is None:
                continue
            value = data[key]
            if not isinstance(value, types) or (key != "feed_forward" and isinstance(value, bool) and bool not in types):
                raise ToolkitError(f"{source}: bundle field {key!r} has type {type(value).__name__}")
        bundle = cls(
            genome=data["genome"],
            config_text=data["config_text"],
            layout=data["layout"],
            scenario=data["scenario"],
            seed=data["seed"],
            fitness=float(data["fitness"]),
            feed_forward=data["feed_forward"],
            generations=data["generations"],
            command=data["command"],
            toolkit_version=data["toolkit_version"],
            created=data["created"],
            spec=_checked_spec(data["spec"], source) if version >= 2 else _derived_spec(data),
        )
        bundle.validate(source)
        return bundle

    def validate(self, source: str = "bundle") -> neat.Config:
        """Check every field (`toolkit.validation`) and that genome, config and layout agree; return the config.

        Every command loads bundles through here, so all of them refuse the same files: strings that
        are not the toolkit's own (layout) or not short printable text, unknown scenarios, genes
        `export` could not compile (NaN, custom functions, feed-forward cycles, CTRNN time
        constants, sizes above the limits), a layout whose width is not the network's input count.
        """
        checked_scenario(self.scenario, f"{source}: bundle scenario")
        checked_text(self.command, f"{source}: bundle command", limit=20_000)
        checked_text(self.created, f"{source}: bundle created", limit=64)
        checked_text(self.toolkit_version, f"{source}: bundle toolkit_version", limit=40, pattern=_VERSION_RE)
        if len(self.config_text) > LIMITS.max_config_bytes:
            raise ToolkitError(f"{source}: the bundle's config text is {len(self.config_text)} characters "
                               f"(at most {LIMITS.max_config_bytes})")
        if self.spec is not None:
            checked_strings(self.spec, f"{source}: bundle spec")
            spec_scenario = (self.spec.get("env") or {}).get("scenario")
            if spec_scenario != self.scenario:
                raise ToolkitError(f"{source}: the bundle is for scenario {self.scenario!r} but its spec says "
                                   f"{str(spec_scenario)[:40]!r}")
        layout = validate_layout(self.layout, f"{source}: bundle layout")
        ignored = (((self.spec or {}).get("search") or {}).get("ignore_inputs")) or []
        unknown = [str(n)[:40] for n in ignored if n not in layout.names]
        if unknown:
            raise ToolkitError(f"{source}: the bundle's spec ignores inputs {unknown} that its layout does not have")
        if layout.scenario != self.scenario:
            raise ToolkitError(f"{source}: the bundle is for scenario {self.scenario!r} but its layout is "
                               f"{layout.scenario!r}'s")
        try:
            config = config_from_text(self.config_text)
        except ToolkitError as exc:
            raise ToolkitError(f"{source}: {exc}") from None
        gc = config.genome_config
        if bool(gc.feed_forward) != bool(self.feed_forward):
            raise ToolkitError(f"{source}: feed_forward={self.feed_forward} but the config says {gc.feed_forward}")
        inputs = self.layout.get("inputs")
        if inputs is not None and len(inputs) != gc.num_inputs:
            raise ToolkitError(
                f"{source}: sensor layout has {len(inputs)} inputs but the config has num_inputs={gc.num_inputs}"
            )
        validate_genome(self.genome, config, self.feed_forward, source=source)
        return config

    # ---- files --------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the bundle atomically: a reader sees the old file or the new one, never half of one."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        payload = pickle.dumps(self.to_dict(), protocol=PICKLE_PROTOCOL)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(payload)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            raise
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ChampionBundle:
        """Load and validate a bundle through the restricted unpickler (no code from the file runs)."""
        path = Path(path)
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise ToolkitError(f"{path}: no such file") from None
        except OSError as exc:
            raise ToolkitError(f"{path}: cannot read ({exc.strerror})") from None
        return cls.loads(data, source=str(path))

    @classmethod
    def loads(cls, data: bytes, source: str = "bundle") -> ChampionBundle:
        """Like `load`, from bytes."""
        from toolkit.safe_pickle import safe_loads  # the restricted unpickler, shared with sources.py

        try:
            obj = safe_loads(data)
        except ToolkitError as exc:
            raise ToolkitError(f"{source}: not a loadable champion bundle: {exc}") from None
        except Exception as exc:  # truncated/corrupt pickle, refused global, ...
            raise ToolkitError(f"{source}: not a loadable champion bundle ({type(exc).__name__}: {exc})") from None
        return cls.from_dict(obj, source=source)

    # ---- use ----------------------------------------------------------------------------------
    def config(self) -> neat.Config:
        """The neat-python config the genome was evolved under."""
        return config_from_text(self.config_text)

    def network(self, config: neat.Config | None = None) -> Any:
        """The genome's phenotype (FeedForwardNetwork or RecurrentNetwork, as the config says)."""
        return make_network(self.genome, config or self.config())


def _checked_spec(spec: dict[str, Any] | None, source: str) -> dict[str, Any] | None:
    """A version-2 bundle's spec record, checked field by field against the declarations (plain data only)."""
    if spec is None:
        return None
    from toolkit.spec import RunSpec  # lazy, like the other spec readers here

    return RunSpec.from_dict(spec, source=f"{source}: bundle spec").to_dict()


def _derived_spec(data: dict[str, Any]) -> dict[str, Any] | None:
    """A version-1 bundle's spec, derived once from its recorded command and config text."""
    from toolkit.spec import from_command  # lazy: only version-1 files need it

    try:
        return from_command(data["command"], data["scenario"], data["config_text"]).to_dict()
    except ToolkitError:
        return None  # a hand-made bundle (unknown scenario): no spec, the task limit applies
