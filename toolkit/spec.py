"""`RunSpec`: one typed description of an evolution run, each knob declared once.

Why one declaration: before this module every `toolkit evolve` option was spelled in about eight
places (defaults, argparse, the options dataclass, the command line, bounds, the resume check, its
canonical form), and consumers recovered settings by parsing the stored command string. Here each
field is a dataclass field whose `knob(...)` carries its default, bounds, choices, help text and
(where the old command line had one) its flag. Everything else is derived from those declarations:

* validation (`RunSpec.validate`), with errors naming the field and its flag;
* the command-line overrides `--set env.max_time=600` and `--set neat.DefaultGenome.bias_mutate_power=0.1`,
  and the hidden old flags (`--max-time 600`), which map to the same fields (`flag_fields`);
* the stored record (`to_dict`, run.json, spec.toml in the run directory, the champion bundle);
* the resume check (`experiment_diff`: a field diff against the checkpoint's spec);
* TOML read (`tomllib`) and write (`to_toml`, written here: the values are scalars and lists);
* the reference table docs/spec.md (`spec_table`, printed by `toolkit evolve --spec-doc`).

neat-python items are not re-declared: `neat` maps `{section: {item: value}}` onto the shipped INI,
whose items are the declaration (any item the shipped file has may be overridden; an unknown one is
refused, as neat-python's own `ConfigParameter` list refuses it).

A spec file may chain stages (`[[stage]]`, each a partial spec): each stage's champion seeds the
next through `search.transfer.init_from`, so a multi-run recipe such as champions/rescue.toml is one
file and one command.

This module imports neither the simulator nor neat-python at import time (the CLI builds its parser
from it, and `toolkit --help` should stay fast).
"""

from __future__ import annotations

import dataclasses
import json
import math
import shlex
import tomllib
import typing
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from toolkit.errors import ToolkitError
from toolkit.option_checks import KINDS

SPEC_VERSION = 1

# ---- the scenario registry's facts the spec derives defaults from (sim.scenarios) ------------------


def scenario_max_time(scenario: str) -> float:
    """The task's time limit for a scenario: 300 s indoors, longer on the big outdoor maps.

    Imported on use: `sim` pulls in numpy for the sensor layout, which `toolkit --help` need not pay.
    """
    from sim.scenarios import UnknownScenario, max_time_s

    try:
        return max_time_s(scenario)
    except UnknownScenario as exc:
        raise ToolkitError(str(exc)) from None


def scenario_lidar_range(scenario: str) -> float:
    """The scenario's default LIDAR range in metres (10 m indoors, 20 m outside)."""
    from sim.layout import default_lidar_range_m

    return float(default_lidar_range_m(scenario))


# ---- declarations ------------------------------------------------------------------------------
_CHECKS = KINDS  # the bounds every toolkit option table shares (toolkit.option_checks)

# The LIDAR encodings and goal modes of sim.layout, spelled here so that building the CLI parser does
# not import the simulator (a test keeps them equal to sim.layout's).
LIDAR_ENCODINGS = ("range", "proximity")
GOAL_MODES = ("beacons", "vector")


def knob(default: Any, help: str, *, check: str | None = None, choices: tuple[str, ...] | None = None,
         flag: str | None = None, kw: str | None = None, const: Any = None, switch: bool = False,
         experiment: bool = True, visible: bool = False, in_command: bool = False) -> Any:
    """Declare one spec field: its default, help, bounds (`check`, a key of `_CHECKS`) and choices.

    `flag` is the old command-line flag that still sets it (`const` for a flag without a value);
    `kw` the old `EvolveOptions` keyword (default: the flag's name with underscores). `switch` marks
    a research feature's on/off field (a run with one on records the feature columns in stats.csv);
    `experiment=False` leaves a field out of the resume check (`run.generations` may grow);
    `visible` shows the flag in `toolkit evolve --help` (the few run-control ones); `in_command`
    writes it into the recorded command even at its default (visible ones always are).
    """
    if check is not None and check not in _CHECKS:
        raise KeyError(check)
    meta = {"help": help, "check": check, "choices": choices, "flag": flag, "kw": kw, "const": const,
            "switch": switch, "experiment": experiment, "visible": visible, "in_command": in_command or visible}
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class Shaping:
    """Training-side changes of the reward; `toolkit eval` always reports the research's reward."""

    charge_early_end: bool = knob(
        False, "charge an episode that ends early (stuck, severe crash) the time term of the seconds it did not "
        "drive, so stopping dead is no longer safer than searching", flag="--charge-early-end", const=True,
        switch=True)
    collision_penalty: float | None = knob(
        None, "cost per collision instead of the scenario's 500 (none = the scenario's)",
        check="finite and non-negative", flag="--collision-penalty", switch=True)
    goal_progress: float = knob(
        0.0, "reward per metre closed on the next goal (potential-based shaping; 0 = off)",
        check="finite and non-negative", flag="--goal-progress", switch=True)
    exploration_cap: int | None = knob(
        None, "new 5 m cells the exploration term pays for (none = the scenario's: indoor and inspection 30, "
        "rescue 60)", check="non-negative", flag="--exploration-cap", switch=True)
    exploration: bool = knob(
        True, "keep the exploration (new-cell) term in the fitness; false is the ablation (training and "
        "validation)", flag="--no-exploration", const=False, switch=True)


@dataclass(frozen=True)
class EnvSettings:
    """The environment every episode of the run is built from."""

    scenario: str = knob("indoor", "scenario: the env and the shipped neat-python config",
                         flag="--scenario", visible=True)
    max_time: float | None = knob(None, "simulated seconds per episode (none = the task's limit: indoor 300, "
                                  "rescue 1200, inspection 1500)", check="positive", flag="--max-time",
                                  kw="max_time_s")
    # in_command: codegen.interface still reads --control-dt from a bundle's command (its spec has it too)
    control_dt: float = knob(0.1, "control period in seconds", check="positive", flag="--control-dt",
                             in_command=True)
    shaping: Shaping = field(default_factory=Shaping)


@dataclass(frozen=True)
class SensorSettings:
    """The sensor layout: what each network input means (it travels with the champion)."""

    lidar_sectors: int = knob(16, "pool the 720 LIDAR rays into K min-range sectors; 0 = all 720 rays",
                              check="0 (all rays) or positive", flag="--lidar-sectors")
    lidar_range: float | None = knob(None, "clip the ranges at this many metres and scale the inputs to it "
                                     "(none = the scenario's: indoor 10, outside 20)", check="finite and positive",
                                     flag="--lidar-range", kw="lidar_range_m")
    lidar_encoding: str = knob("range", "LIDAR inputs as range d/R (1 = free) or proximity 1 - d/R (0 = free)",
                               choices=LIDAR_ENCODINGS, flag="--lidar-encoding")
    goal_mode: str = knob("beacons", "goal inputs: a left/right beacon pair per target, or a vector to the "
                          "next target", choices=GOAL_MODES, flag="--goal-mode")
    pooled_beacons: bool = knob(False, "with beacons: one left/right pair lit by any unvisited target instead "
                                "of a pair per target", flag="--pooled-beacons", const=True)
    # on-board inputs (after hazard): what the rover's own computer knows; see sim.layout.make_layout
    home_vector: bool = knob(False, "inputs home_dx, home_dy: the start in the rover's frame from dead reckoning "
                             "(odometer scale error and heading drift per episode; saturates at 10 m)")
    mission_clock: bool = knob(False, "input mission_clock: simulated time over the episode's time limit")
    targets_left: bool = knob(False, "input targets_left: targets still needed before the return pays, over "
                              "that number (0 = go home)")


@dataclass(frozen=True)
class Novelty:
    """Novelty search (final position and coverage descriptor, an archive, k-nearest novelty)."""

    on: bool = knob(False, "novelty search; the champion is still chosen on the objective", flag="--novelty",
                    const=True, kw="novelty", switch=True)
    weight: float = knob(1.0, "fitness = (1-W) objective + W novelty, both min-max scaled per generation",
                         check="in [0, 1]", flag="--novelty-weight", kw="novelty_weight")
    k: int = knob(15, "nearest neighbours in the novelty score", check="at least 1", flag="--novelty-k",
                  kw="novelty_k")


@dataclass(frozen=True)
class Reinject:
    """Diversity re-injection: fresh minimal genomes replace the weakest offspring or genomes."""

    every: int = knob(0, "every K generations (0 = off)", check="non-negative", flag="--reinject-every",
                      kw="reinject_every", switch=True)
    count: int = knob(0, "genomes re-injected each time", check="non-negative", flag="--reinject", kw="reinject")
    replace: str = knob("offspring", "what the fresh genomes replace: offspring (the children of the weakest "
                        "parents) or lowest (the research's: the lowest-fitness genomes of the generation, which "
                        "then neither breed nor survive as elites)", choices=("offspring", "lowest"))


@dataclass(frozen=True)
class Boost:
    """Stagnation boost: raise the structural mutation rates when the champion stalls."""

    patience: int = knob(0, "generations without a better champion before a boost (0 = off)",
                         check="0 (off) or positive", flag="--stagnation-boost", kw="stagnation_boost", switch=True)
    generations: int = knob(20, "how long a boost lasts", check="at least 1", flag="--boost-generations",
                            kw="boost_generations")
    conn_add: float = knob(0.6, "conn_add_prob during a boost (shipped 0.5)", check="a probability in [0, 1]",
                           flag="--boost-conn-add", kw="boost_conn_add")
    node_add: float | None = knob(None, "node_add_prob during a boost (none = unchanged)",
                                  check="a probability in [0, 1]", flag="--boost-node-add", kw="boost_node_add")


@dataclass(frozen=True)
class Transfer:
    """Transfer: seed the first generation from a champion (inputs matched by name, or by role)."""

    init_from: str | None = knob(None, "champion bundle whose clones and mutated copies form the first "
                                 "generation (in a staged spec: the previous stage's champion)",
                                 flag="--init-from", switch=True)
    clones: int = knob(20, "exact clones among the first generation (at most run.pop)", check="non-negative",
                       flag="--init-clones", kw="init_clones")
    match: str = knob("name", "how the champion's inputs find this run's: name (a missing input is refused) or "
                      "role (beacon pairs by target index, a pooled pair onto every pair; links from the pairs "
                      "of targets this scenario lacks are dropped and listed in run.json)",
                      choices=("name", "role"))


@dataclass(frozen=True)
class SearchSettings:
    """The opt-in search features (docs/evolution.md); all off by default."""

    novelty: Novelty = field(default_factory=Novelty)
    reinject: Reinject = field(default_factory=Reinject)
    boost: Boost = field(default_factory=Boost)
    transfer: Transfer = field(default_factory=Transfer)
    ignore_inputs: tuple[str, ...] = knob((), "layout inputs evolution may not connect (the layout and the "
                                          "firmware keep them)", flag="--ignore-inputs", switch=True)


@dataclass(frozen=True)
class RunSettings:
    """Run control that defines the experiment (workers, progress and Dask do not change the result)."""

    generations: int = knob(10, "total generations of the run, resumed ones included", check="at least 1",
                            flag="--generations", experiment=False, visible=True)
    pop: int = knob(100, "population size (the research's 100)", check="at least 2", flag="--pop", visible=True)
    seed: int = knob(0, "run seed: neat-python's RNG and every episode's map", check="non-negative",
                     flag="--seed", visible=True)
    episodes: int = knob(3, "episodes per genome per generation; fitness = their mean", check="at least 1",
                         flag="--episodes")
    validation_episodes: int = knob(5, "fixed validation maps the top genomes are re-scored on to pick the "
                                    "champion; 0 = best training fitness", check="0 (off) or positive",
                                    flag="--validation-episodes")
    validation_candidates: int = knob(3, "how many of each generation's top genomes are re-scored",
                                      check="at least 1", flag="--validation-candidates")


# neat-python items a spec may not set: they follow other fields.
_NEAT_DERIVED = {"num_inputs": "the sensor layout (sensors.*)", "pop_size": "run.pop"}


@dataclass(frozen=True)
class RunSpec:
    """Everything that decides an evolution run's result, in one frozen value."""

    env: EnvSettings = field(default_factory=EnvSettings)
    sensors: SensorSettings = field(default_factory=SensorSettings)
    search: SearchSettings = field(default_factory=SearchSettings)
    run: RunSettings = field(default_factory=RunSettings)
    # {section: {item: value}}: items of the shipped neat-python INI to override for this run
    neat: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    # ---- access ---------------------------------------------------------------------------------
    def get(self, path: str) -> Any:
        """The value at a dotted path (`env.shaping.goal_progress`, `neat.DefaultGenome.num_hidden`)."""
        if path.startswith("neat."):
            _, section, item = _neat_path(path)
            return self.neat.get(section, {}).get(item)
        obj: Any = self
        for part in path.split("."):
            obj = getattr(obj, part)
        return obj

    def replace(self, changes: Mapping[str, Any]) -> RunSpec:
        """A copy with `{dotted path: value}` changed (values already typed; `apply` parses text)."""
        spec = self
        for path, value in changes.items():
            spec = _replace_path(spec, path, value)
        return spec

    def resolved(self) -> RunSpec:
        """The spec with the scenario's episode time filled in (what the run records and uses)."""
        if self.env.max_time is not None:
            return self
        return self.replace({"env.max_time": scenario_max_time(self.env.scenario)})

    def any_feature(self) -> bool:
        """True when a research feature is on or a neat-python item is overridden.

        Such a run writes the feature columns into stats.csv and its feature state into checkpoints;
        a plain run takes the plain code path, as before these features existed.
        """
        if any(items for items in self.neat.values()):
            return True
        default = RunSpec()
        return any(f.switch and self.get(f.path) != default.get(f.path) for f in FIELDS)

    # ---- validation ----------------------------------------------------------------------------
    def validate(self) -> RunSpec:
        """Check every field against its declaration and the cross-field rules; returns self."""
        for f in FIELDS:
            value = self.get(f.path)
            f.check_type(value)
            if value is None:
                continue
            if f.check is not None and not _CHECKS[f.check](value):
                raise ToolkitError(f"{f.label} must be {f.check}, got {value}")
            if f.choices is not None and value not in f.choices:
                raise ToolkitError(f"{f.label} must be one of {', '.join(f.choices)}, got {value!r}")
        r = self.search.reinject
        if bool(r.every) != bool(r.count):
            raise ToolkitError("search.reinject.every and search.reinject.count (--reinject-every K --reinject N) "
                               "go together (both positive)")
        if r.count >= self.run.pop:
            raise ToolkitError(f"search.reinject.count {r.count} must be smaller than run.pop {self.run.pop}")
        if len(set(self.search.ignore_inputs)) != len(self.search.ignore_inputs):
            raise ToolkitError(f"--ignore-inputs lists a name twice: {','.join(self.search.ignore_inputs)}")
        for section, items in self.neat.items():
            if not isinstance(items, Mapping):
                raise ToolkitError(f"neat.{section} must be a table of items, got {items!r}")
            for item in items:
                if item in _NEAT_DERIVED:
                    raise ToolkitError(f"neat.{section}.{item} is not set by hand: it follows {_NEAT_DERIVED[item]}")
        return self

    # ---- record ---------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The record: nested builtins, every field (None included), plus the spec version."""
        out = _section_dict(self)
        out["neat"] = {s: dict(items) for s, items in self.neat.items() if items}
        out["spec_version"] = SPEC_VERSION
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "spec") -> RunSpec:
        """Rebuild a spec from `to_dict`'s record or a TOML file's tables; unknown keys are refused."""
        data = dict(data)
        version = data.pop("spec_version", SPEC_VERSION)
        if version != SPEC_VERSION:
            raise ToolkitError(f"{source}: spec_version {version!r} is not supported (this toolkit reads {SPEC_VERSION})")
        return _merge(cls(), data, "", source).validate()

    def to_toml(self, header: str = "") -> str:
        """The spec as a TOML document (None-valued fields are left out: a missing key is its default)."""
        return _to_toml(self.to_dict(), header)

    def experiment_diff(self, other: RunSpec) -> list[tuple[str, Any, Any]]:
        """[(path, self's value, other's value)] of the experiment fields that differ, in canonical form.

        Why canonical: a checkpoint records "none" for the scenario's LIDAR range and episode time;
        `--lidar-range 10` on an indoor run says the same thing and is no conflict.
        """
        a, b = self.canonical(), other.canonical()
        out = [(f.path, self.get(f.path), other.get(f.path)) for f in FIELDS
               if f.experiment and a.get(f.path) != b.get(f.path)]
        na, nb = a.neat_items(), b.neat_items()
        out += [(f"neat.{s}.{i}", na.get((s, i)), nb.get((s, i))) for s, i in sorted(set(na) | set(nb))
                if not _same_ini_value(na.get((s, i)), nb.get((s, i)))]
        return out

    def canonical(self) -> RunSpec:
        """One spelling per meaning: the scenario's defaults filled in, name lists sorted."""
        spec = self.resolved()
        if spec.sensors.lidar_range is None:
            spec = spec.replace({"sensors.lidar_range": scenario_lidar_range(spec.env.scenario)})
        spec = spec.replace({"search.ignore_inputs": tuple(sorted(spec.search.ignore_inputs))})
        if spec.neat:  # an override that repeats the shipped value changes nothing
            from toolkit.neat_config import (  # lazy: neat-python, see module doc
                ini_items,
                scenario_config_path,
            )

            shipped = ini_items(scenario_config_path(spec.env.scenario).read_text())
            spec = spec.replace({f"neat.{s}.{i}": None for (s, i), v in spec.neat_items().items()
                                 if _same_ini_value(v, shipped.get((s, i)))})
        return spec

    def neat_items(self) -> dict[tuple[str, str], str]:
        """{(section, item): value as the INI text writes it} of the overrides."""
        return {(s, i): format_neat_value(v) for s, items in self.neat.items() for i, v in items.items()}

    def overrides(self) -> list[str]:
        """`--set`/flag words that turn the default spec into this one (for the recorded command)."""
        default = RunSpec()
        words: list[str] = []
        for f in FIELDS:
            value = self.get(f.path)
            if value == default.get(f.path) and not f.in_command:
                continue
            if f.flag is not None and f.const is not None and value == f.const:
                words.append(f.flag)
            elif f.flag is not None and value is not None and f.const is None:
                words += [f.flag, f.format(value)]
            else:
                words += ["--set", f"{f.path}={f.format(value)}"]
        for (s, i), v in sorted(self.neat_items().items()):
            words += ["--set", f"neat.{s}.{i}={v}"]
        return words

    def command(self, out: str | Path, workers: int | None = None) -> str:
        """A command line that reproduces this run (run.json and the bundle carry it, beside the spec)."""
        parts = ["toolkit", "evolve", *self.overrides(), "--out", str(out)]
        if workers is not None:
            parts += ["--workers", str(workers)]
        return shlex.join(parts)


# ---- field table -------------------------------------------------------------------------------
@dataclass(frozen=True)
class FieldInfo:
    """One declared field, flattened: its dotted path, type and `knob` metadata."""

    path: str
    type: Any
    default: Any
    help: str
    check: str | None
    choices: tuple[str, ...] | None
    flag: str | None
    kw: str
    const: Any
    switch: bool
    experiment: bool
    visible: bool
    in_command: bool

    @property
    def label(self) -> str:
        """How errors name the field: its path, and the old flag where it has one."""
        return f"{self.path}: {self.flag}" if self.flag else self.path

    @property
    def optional(self) -> bool:
        return type(None) in typing.get_args(self.type)

    @property
    def base(self) -> Any:
        """The type without `| None` (bool, int, float, str or tuple)."""
        args = [a for a in typing.get_args(self.type) if a is not type(None)]
        if typing.get_origin(self.type) is tuple:
            return tuple
        return args[0] if args else self.type

    def parse(self, text: str) -> Any:
        """A command-line value (`--set path=TEXT` or an old flag's argument) as this field's type."""
        raw = text.strip()
        if self.optional and raw.lower() in ("none", "null", ""):
            return None
        base = self.base
        try:
            if base is bool:
                low = raw.lower()
                if low not in ("true", "false", "1", "0", "yes", "no", "on", "off"):
                    raise ValueError(raw)
                return low in ("true", "1", "yes", "on")
            if base is int:
                return int(raw)
            if base is float:
                return float(raw)
            if base is tuple:
                return tuple(n.strip() for n in raw.split(",") if n.strip())
        except ValueError:
            raise ToolkitError(f"{self.label}: {text!r} is not a {base.__name__}") from None
        return raw

    def check_type(self, value: Any) -> None:
        """Refuse a value of the wrong type (a TOML file's `pop = "50"`, say)."""
        if value is None:
            if not self.optional:
                raise ToolkitError(f"{self.label} may not be none")
            return
        base = self.base
        ok = {bool: lambda v: isinstance(v, bool),
              int: lambda v: isinstance(v, int) and not isinstance(v, bool),
              float: lambda v: isinstance(v, float),
              str: lambda v: isinstance(v, str),
              tuple: lambda v: isinstance(v, tuple) and all(isinstance(x, str) for x in v)}[base]
        if not ok(value):
            raise ToolkitError(f"{self.label} must be a {_type_name(self.type)}, got {value!r}")

    def coerce(self, value: Any, source: str) -> Any:
        """A TOML/record value as this field's type (int -> float, list -> tuple), then type-checked."""
        if self.base is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if self.base is tuple and isinstance(value, list):
            value = tuple(value)
        if self.base is tuple and isinstance(value, str):
            value = self.parse(value)
        try:
            self.check_type(value)
        except ToolkitError as exc:
            raise ToolkitError(f"{source}: {exc}") from None
        return value

    def format(self, value: Any) -> str:
        """The value as a command-line word (the inverse of `parse`)."""
        if isinstance(value, bool):
            return "true" if value else "false"
        if isinstance(value, float):
            return f"{value:g}" if float(f"{value:g}") == value else repr(value)
        if isinstance(value, tuple):
            return ",".join(value)
        return "none" if value is None else str(value)


def _type_name(tp: Any) -> str:
    args = typing.get_args(tp)
    if typing.get_origin(tp) is tuple:
        return "list of names"
    names = [a.__name__ for a in args if a is not type(None)] if args else [tp.__name__]
    return " or ".join(names) + (" or none" if type(None) in args else "")


def _walk(cls: type, prefix: str = "") -> Iterator[FieldInfo]:
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        path = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(tp):
            yield from _walk(tp, path + ".")
            continue
        if f.name == "neat" and not prefix:
            continue
        m = f.metadata
        flag = m.get("flag")
        kw = m.get("kw") or (flag[2:].replace("-", "_") if flag else path.replace(".", "_"))
        yield FieldInfo(path=path, type=tp, default=f.default, help=m.get("help", ""), check=m.get("check"),
                        choices=m.get("choices"), flag=flag, kw=kw, const=m.get("const"),
                        switch=bool(m.get("switch")), experiment=m.get("experiment", True),
                        visible=bool(m.get("visible")), in_command=bool(m.get("in_command")))


# Every declared field, in declaration order: the one list all the derived tables come from.
FIELDS: tuple[FieldInfo, ...] = tuple(_walk(RunSpec))
BY_PATH: dict[str, FieldInfo] = {f.path: f for f in FIELDS}
BY_KW: dict[str, FieldInfo] = {f.kw: f for f in FIELDS}


def field_info(path: str) -> FieldInfo:
    """The declaration at `path`; a clear error naming the known sections otherwise."""
    try:
        return BY_PATH[path]
    except KeyError:
        sections = sorted({p.rsplit(".", 1)[0] for p in BY_PATH})
        raise ToolkitError(f"unknown spec field {path!r} (sections: {', '.join(sections)}, neat.SECTION.ITEM; "
                           "docs/spec.md lists every field)") from None


def _neat_path(path: str) -> tuple[str, str, str]:
    parts = path.split(".")
    if len(parts) != 3 or parts[0] != "neat" or not all(parts):
        raise ToolkitError(f"{path!r}: a neat-python item is written neat.SECTION.ITEM, "
                           "e.g. neat.DefaultGenome.bias_mutate_power")
    return parts[0], parts[1], parts[2]


def _replace_path(obj: Any, path: str, value: Any) -> Any:
    if path.startswith("neat."):
        _, section, item = _neat_path(path)
        neat = {s: dict(items) for s, items in obj.neat.items()}
        if value is None:
            neat.get(section, {}).pop(item, None)
        else:
            neat.setdefault(section, {})[item] = value
        return dataclasses.replace(obj, neat={s: items for s, items in neat.items() if items})
    head, _, rest = path.partition(".")
    if not rest:
        return dataclasses.replace(obj, **{head: value})
    return dataclasses.replace(obj, **{head: _replace_path(getattr(obj, head), rest, value)})


def _section_dict(obj: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if f.name == "neat" and isinstance(obj, RunSpec):
            continue
        if dataclasses.is_dataclass(v):
            out[f.name] = _section_dict(v)
        else:
            out[f.name] = list(v) if isinstance(v, tuple) else v
    return out


def _merge(spec: RunSpec, data: Mapping[str, Any], prefix: str, source: str) -> RunSpec:
    """`spec` with a nested table (TOML or record) applied; unknown keys are an error."""
    changes: dict[str, Any] = {}

    def walk(table: Mapping[str, Any], pre: str) -> None:
        for key, value in table.items():
            path = f"{pre}{key}"
            if path == "neat":
                if not isinstance(value, Mapping):
                    raise ToolkitError(f"{source}: [neat] must hold [neat.SECTION] tables")
                for section, items in value.items():
                    if not isinstance(items, Mapping):
                        raise ToolkitError(f"{source}: neat.{section} must be a table of neat-python items")
                    for item, v in items.items():
                        changes[f"neat.{section}.{item}"] = v
                continue
            if path in BY_PATH:
                changes[path] = BY_PATH[path].coerce(value, source)
            elif isinstance(value, Mapping) and any(p.startswith(path + ".") for p in BY_PATH):
                walk(value, path + ".")
            else:
                field_info(path)  # raises the unknown-field error
                raise ToolkitError(f"{source}: {path} must be a value, not a table")

    try:
        walk(data, prefix)
    except ToolkitError as exc:
        msg = str(exc)
        raise ToolkitError(msg if msg.startswith(source) else f"{source}: {msg}") from None
    return spec.replace(changes)


# ---- text overrides (--set) --------------------------------------------------------------------
def parse_assignment(text: str) -> tuple[str, Any]:
    """`env.max_time=600` as (path, typed value); neat items keep TOML-like typing (true, 0.1, names)."""
    path, eq, value = text.partition("=")
    path = path.strip()
    if not eq or not path:
        raise ToolkitError(f"--set {text!r}: expected PATH=VALUE, e.g. env.max_time=600")
    if path.startswith("neat."):
        _neat_path(path)
        return path, parse_neat_value(value)
    return path, field_info(path).parse(value)


def parse_neat_value(text: str) -> Any:
    """A neat-python item's value from the command line: a TOML scalar if it reads as one, else the text."""
    raw = text.strip()
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


def _same_ini_value(a: str | None, b: str | None) -> bool:
    """Two INI value texts that neat-python reads alike (`0.10` and `0.1`, `false` and `False`)."""
    if a is None or b is None:
        return a is b
    if a == b or a.lower() == b.lower() and a.lower() in ("true", "false"):
        return True
    try:
        return float(a) == float(b)
    except ValueError:
        return " ".join(a.split()) == " ".join(b.split())


def format_neat_value(value: Any) -> str:
    """How the INI text writes a value (neat-python's own spelling: True/False, space-separated lists)."""
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, list | tuple):
        return " ".join(format_neat_value(v) for v in value)
    return str(value)


def apply(spec: RunSpec, assignments: Mapping[str, Any] | list[tuple[str, Any]]) -> RunSpec:
    """`spec` with typed (path, value) assignments applied and validated."""
    items = assignments.items() if isinstance(assignments, Mapping) else assignments
    changes: dict[str, Any] = {}
    for path, value in items:
        if not path.startswith("neat."):
            field_info(path)
        changes[path] = value
    return spec.replace(changes).validate()


# ---- the old flags and keywords (hidden aliases of the same declarations) -----------------------
def flag_fields() -> list[FieldInfo]:
    """Fields that an old command-line flag still sets (the CLI adds them hidden, from this list)."""
    return [f for f in FIELDS if f.flag]


def from_kwargs(base: RunSpec | None = None, **kwargs: Any) -> RunSpec:
    """`base` (default: the declared defaults) changed by the old `EvolveOptions` keywords
    (`max_time_s=10.0`, `novelty=True`, ...: each field's declared `kw`), validated."""
    changes: dict[str, Any] = {}
    for kw, value in kwargs.items():
        f = BY_KW.get(kw)
        if f is None:
            raise TypeError(f"unknown run option {kw!r} (spec fields: docs/spec.md)")
        if f.const is not None:  # a flag without a value: True means "given", i.e. the flag's value
            value = f.const if value else f.default
        elif f.base is tuple and isinstance(value, str):
            value = f.parse(value)
        elif f.base is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        elif f.base is str and isinstance(value, Path):
            value = str(value)
        changes[f.path] = value
    return (base or RunSpec()).replace(changes).validate()


def kw_value(spec: RunSpec, kw: str) -> Any:
    """The old `EvolveOptions` attribute `kw` read from `spec` (`no_exploration` is "exploration off")."""
    f = BY_KW[kw]
    value = spec.get(f.path)
    return value == f.const if f.const is not None else value


def neat_overrides_from_text(scenario: str, config_text: str) -> dict[str, dict[str, str]]:
    """{section: {item: value}} where `config_text` differs from the scenario's shipped INI.

    How a record written before the spec existed (a version-1 bundle, an old checkpoint) gets its
    neat-python overrides back: the config text is the experiment's record, so no flag table is needed.
    """
    from toolkit.neat_config import ini_items, scenario_config_path  # lazy: neat-python, see module doc

    shipped = ini_items(scenario_config_path(scenario).read_text())
    given = ini_items(config_text)
    out: dict[str, dict[str, str]] = {}
    for (section, item), value in given.items():
        if item in _NEAT_DERIVED:
            continue
        if shipped.get((section, item)) != value:
            out.setdefault(section, {})[item] = value
    return out


def from_legacy(options: Mapping[str, Any], features: Mapping[str, Any], config_text: str) -> RunSpec:
    """The spec of a checkpoint written before the spec existed (its `options` and `features` dicts)."""
    known = {k: v for k, v in {**options, **features}.items() if k in BY_KW}
    spec = from_kwargs(**known)
    return spec.replace({f"neat.{s}.{i}": v for s, items in
                         neat_overrides_from_text(spec.env.scenario, config_text).items() for i, v in items.items()})


def from_command(command: str, scenario: str, config_text: str) -> RunSpec:
    """The spec of a version-1 champion bundle, derived once from its recorded command and config text.

    The command's old flags are read through the same declarations as the CLI's aliases; unknown
    words (the neat-item flags of that time, --workers, --out) are skipped, and the neat-python items
    come from the config text itself.
    """
    try:
        words = shlex.split(command)
    except ValueError:
        words = []
    by_flag = {f.flag: f for f in FIELDS if f.flag}
    changes: dict[str, Any] = {"env.scenario": scenario}
    i = 0
    while i < len(words):
        f = by_flag.get(words[i])
        if f is None:
            i += 1
            continue
        if f.const is not None:
            changes[f.path] = f.const
            i += 1
            continue
        if i + 1 < len(words):
            try:
                changes[f.path] = f.parse(words[i + 1])
            except ToolkitError:
                pass
        i += 2
    spec = RunSpec().replace(changes)
    spec = spec.replace({f"neat.{s}.{i}": v for s, items in neat_overrides_from_text(scenario, config_text).items()
                         for i, v in items.items()})
    return spec.resolved()


# ---- files and stages --------------------------------------------------------------------------
@dataclass(frozen=True)
class Stage:
    """One run of a staged spec: a name (its subdirectory), the spec it runs, and its screening.

    `screen` (a stage's `screen = {seeds = [...], ...}`, toolkit.screening): the stage runs once
    per seed and keeps the champion that does best on screening maps.
    """

    name: str
    spec: RunSpec
    screen: Any = None  # toolkit.screening.Screen | None


def load_spec_file(path: str | Path) -> tuple[RunSpec, list[tuple[str, dict[str, Any]]]]:
    """(base spec, [(stage name, stage table)]) of a TOML spec file; no stages = one plain run."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ToolkitError(f"{path}: no such spec file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ToolkitError(f"{path}: not a TOML file ({exc})") from None
    raw_stages = data.pop("stage", [])
    if not isinstance(raw_stages, list):
        raise ToolkitError(f"{path}: stages are written [[stage]], an array of tables")
    base = RunSpec.from_dict(data, source=str(path))
    stages: list[tuple[str, dict[str, Any]]] = []
    for n, table in enumerate(raw_stages):
        table = dict(table)
        name = str(table.pop("name", f"stage{n + 1}"))
        if not name or "/" in name or name.startswith("."):
            raise ToolkitError(f"{path}: stage name {name!r} is not a directory name")
        if name in {s for s, _ in stages}:
            raise ToolkitError(f"{path}: two stages are named {name!r}")
        stages.append((name, table))
    return base, stages


def expand_stages(base: RunSpec, stages: list[tuple[str, dict[str, Any]]], out: Path,
                  cli: list[tuple[str, Any]], source: str = "spec") -> list[Stage]:
    """The runs a spec file describes: each stage = base + its table + the command line's overrides.

    A stage after the first that names no `search.transfer.init_from` of its own is seeded from the
    previous stage's champion (OUT/<previous>/champion.pkl): that is what chains a recipe.
    """
    if not stages:
        return [Stage("", apply(base, cli))]
    from toolkit.screening import parse_screen

    runs: list[Stage] = []
    for n, (name, table) in enumerate(stages):
        table = dict(table)
        where = f"{source} [[stage]] {name}"
        screen = parse_screen(table.pop("screen"), where) if "screen" in table else None
        spec = _merge(base, table, "", where)
        own_init = "search" in table and "init_from" in table["search"].get("transfer", {})
        if n > 0 and not own_init:
            spec = spec.replace({"search.transfer.init_from": str(out / runs[-1].name / "champion.pkl")})
        runs.append(Stage(name, apply(spec, cli), screen))
    return runs


# ---- TOML writing ------------------------------------------------------------------------------
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML spelling for {v!r}")


def _toml_key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def _to_toml(data: Mapping[str, Any], header: str = "") -> str:
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]

    def table(name: str, body: Mapping[str, Any]) -> None:
        scalars = [(k, v) for k, v in body.items() if not isinstance(v, Mapping) and v is not None]
        if scalars or not any(isinstance(v, Mapping) for v in body.values()):
            if name:
                lines.append("")
                lines.append(f"[{name}]")
            lines.extend(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in scalars)
        for k, v in body.items():
            if isinstance(v, Mapping):
                table(f"{name}.{_toml_key(k)}" if name else _toml_key(k), v)

    table("", data)
    return "\n".join(lines).lstrip("\n") + "\n"


# ---- docs ---------------------------------------------------------------------------------------
def spec_table() -> str:
    """docs/spec.md: every declared field with its type, default, bounds, old flag and help."""
    rows = ["| field | type | default | allowed | flag | what it does |", "|---|---|---|---|---|---|"]
    for f in FIELDS:
        allowed = f.check or (", ".join(f.choices) if f.choices else "")
        default = f.format(f.default) if f.default != () else "(none)"
        flag = f"`{f.flag}`" if f.flag else ""
        rows.append(f"| `{f.path}` | {_type_name(f.type)} | `{default}` | {allowed} | {flag} | {f.help} |")
    return (
        "# The run spec (`toolkit evolve SPEC.toml`)\n\n"
        "Generated from the declarations in `toolkit/spec.py` by `toolkit evolve --spec-doc`; a test keeps "
        "this file up to date.\n\n"
        "A spec is a TOML file of these tables (every key optional; a missing key is its default). "
        "`--set PATH=VALUE` overrides one field on the command line; the flags in the table set the same "
        "field (`--scenario`, `--generations`, `--pop`, `--seed` are shown by `--help`, the others are the "
        "earlier versions' flags, kept as aliases). `none` is written by leaving the key out (or `--set PATH=none`).\n\n"
        + "\n".join(rows) + "\n\n"
        "## neat-python items: `[neat.SECTION]`\n\n"
        "Any item of the scenario's shipped INI (`toolkit/configs/<scenario>.ini`) may be overridden, e.g.\n\n"
        "```toml\n[neat.DefaultGenome]\nfeed_forward = false          # recurrent networks\nnum_hidden = 2\n"
        "activation_options = \"tanh\"\nbias_mutate_power = 0.05\ninitial_connection = \"partial_direct 0.3\"\n"
        "aggregation_options = [\"sum\", \"min\", \"max\"]   # a list is written space-separated\n```\n\n"
        "or `--set neat.DefaultGenome.bias_mutate_power=0.1`. An item the shipped file does not have is refused; "
        "`num_inputs` follows the sensor layout and `pop_size` `run.pop`. The value is written into the run's "
        "config.ini as neat-python spells it, and neat-python checks it before the run starts.\n\n"
        "## Stages: `[[stage]]`\n\n"
        "A spec may chain runs. Each `[[stage]]` table has a `name` (its subdirectory of `--out`) and any "
        "of the tables above, applied over the file's own; a stage after the first is seeded from the previous "
        "stage's champion (`search.transfer.init_from`) unless it names its own. `--set` and the flags apply "
        "to every stage. The shipped champions' recipes are `champions/<scenario>.toml`.\n\n"
        "A stage may be **screened**: `screen = {seeds = [1, 2, 3, 4], maps = 20, block = 1}` runs it once per "
        "`run.seed` listed (into `<name>/seed-<s>`), evaluates each champion on `maps` screening maps (`toolkit "
        "eval --maps screening --seed BLOCK`; optional `max_time`, default the task's limit) and keeps the one "
        "with the most successes, then the highest mean reward, as the stage's champion "
        "(`<name>/screen.json` records every candidate; toolkit/screening.py).\n"
    )
