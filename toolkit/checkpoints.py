"""neat-python checkpoints for `toolkit evolve --resume`, written atomically and read with an allowlist.

We keep neat-python's own format (`neat.Checkpointer`: a gzip'd pickle of
`(generation, config, population, species_set, random_state)`) so a checkpoint stays usable with
plain neat-python. Three things differ from `neat.Checkpointer`:

* **Loading is restricted.** A checkpoint is a full pickle (config object, gene classes, activation
  functions), so `pickle.load` on a file from elsewhere would run whatever the file says. Instead
  `restore_checkpoint` uses an unpickler that resolves only an explicit allowlist: the neat-python
  classes a checkpoint contains, functions *defined in* `neat.activations` / `neat.aggregations`
  (the node functions a config may name), and `set`/`frozenset`. No dotted names, nothing imported
  into a neat module (so `neat.checkpoint.pickle` or `neat.population.random` are refused). The
  files are still meant to be ones this toolkit wrote: the allowlist stops code execution, it does
  not validate the evolutionary state.
* **Reporters stay out.** `DefaultSpeciesSet` keeps a reference to the population's `ReporterSet`,
  so neat-python would pickle every reporter (our progress bar included). We detach it while saving;
  `neat.Population` re-attaches its own on restore.
* **Checkpointing does not perturb the run.** neat-python 2.0.0 consumes a node id from the live
  node indexer whenever the config is pickled; we restore the counter, so a run's result does not
  depend on `--checkpoint-every`, and a resumed run equals the uninterrupted one.
* **Writes are atomic** (temporary file + `os.replace`) and print nothing (the progress bar owns
  the terminal). The run's toolkit metadata (exact config text, layout, seeds...) rides along as an
  attribute of the pickled config, `toolkit_run`, so `--resume` needs nothing but the file.
"""

from __future__ import annotations

import gzip
import io
import itertools
import os
import pickle
import random
import tempfile
import types
from pathlib import Path
from typing import Any

import neat
from neat.reporting import ReporterSet

from toolkit.errors import ToolkitError
from toolkit.validation import LIMITS, validate_genome

CHECKPOINT_PREFIX = "neat-checkpoint-"

_ALLOWED_CLASSES: dict[str, set[str]] = {
    "neat.config": {"Config", "DefaultClassConfig", "ConfigParameter"},
    "neat.genome": {"DefaultGenome", "DefaultGenomeConfig"},
    "neat.genes": {"DefaultNodeGene", "DefaultConnectionGene", "BaseGene"},
    "neat.attributes": {"FloatAttribute", "BoolAttribute", "StringAttribute", "IntegerAttribute", "BaseAttribute"},
    "neat.activations": {"ActivationFunctionSet"},
    "neat.aggregations": {"AggregationFunctionSet"},
    "neat.reproduction": {"DefaultReproduction"},
    "neat.species": {"DefaultSpeciesSet", "Species", "GenomeDistanceCache"},
    "neat.stagnation": {"DefaultStagnation"},
    "neat.innovation": {"InnovationTracker"},
    "neat.reporting": {"ReporterSet"},
    "builtins": {"set", "frozenset", "int", "float", "bool", "str", "list", "dict", "tuple"},
}
_FUNCTION_MODULES = {"neat.activations", "neat.aggregations"}


class _RestrictedUnpickler(pickle.Unpickler):
    """Resolves only the allowlist above; anything else is an `UnpicklingError`."""

    def find_class(self, module: str, name: str) -> Any:
        if "." not in name:
            if name in _ALLOWED_CLASSES.get(module, ()):
                return super().find_class(module, name)
            if module in _FUNCTION_MODULES:
                obj = getattr(__import__(module, fromlist=[name]), name, None)
                if isinstance(obj, types.FunctionType) and obj.__module__ == module:
                    return obj
        raise pickle.UnpicklingError(f"checkpoint refers to {module}.{name}, which is not on the allowlist")


def restricted_load(data: bytes) -> Any:
    """Unpickle checkpoint bytes through the allowlist."""
    return _RestrictedUnpickler(io.BytesIO(data)).load()


class RunCheckpointer(neat.Checkpointer):
    """`neat.Checkpointer` that writes atomically, silently, without reporters, plus run metadata."""

    def __init__(self, directory: str | os.PathLike[str], generation_interval: int, run_meta: dict[str, Any]) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        super().__init__(generation_interval, None, filename_prefix=str(self.directory / CHECKPOINT_PREFIX))
        self.run_meta = run_meta
        self.last_path: Path | None = None

    def save_checkpoint(self, config: Any, population: Any, species_set: Any, generation: int) -> None:
        path = Path(f"{self.filename_prefix}{generation}")
        reporters = species_set.reporters
        species_set.reporters = ReporterSet()
        had_meta = hasattr(config, "toolkit_run")
        config.toolkit_run = dict(self.run_meta)
        gc = config.genome_config
        # neat-python 2.0.0's DefaultGenomeConfig.__getstate__ calls next() on the *live* node
        # indexer, so pickling a config skips a node id in the running evolution: a run that
        # checkpoints would differ from one that does not, and from its own resumed continuation.
        # Peek the next id, pickle, then put back a counter that still yields it.
        next_node = None
        if gc.node_indexer is not None:
            next_node = next(gc.node_indexer)
            gc.node_indexer = itertools.count(next_node)
        try:
            data = (generation, config, population, species_set, random.getstate())
            payload = pickle.dumps(data, protocol=pickle.HIGHEST_PROTOCOL)
        finally:
            species_set.reporters = reporters
            if next_node is not None:
                gc.node_indexer = itertools.count(next_node)
            if not had_meta:
                del config.toolkit_run
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", compresslevel=5, mtime=0) as f:
                f.write(payload)
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        self.last_path = path


def _inflate(path: Path, limit: int) -> bytes:
    """The checkpoint's decompressed bytes, refusing more than `limit` (a small gzip can inflate to GBs)."""
    chunks, total = [], 0
    try:
        with gzip.open(path, "rb") as f:
            while True:
                chunk = f.read(1 << 20)
                if not chunk:
                    break
                total += len(chunk)
                if total > limit:
                    raise ToolkitError(f"{path}: the checkpoint inflates to more than {limit} bytes; refused "
                                       "(a neat-python checkpoint of a toolkit run is a few MB)")
                chunks.append(chunk)
    except FileNotFoundError:
        raise ToolkitError(f"{path}: no such checkpoint") from None
    except IsADirectoryError:
        raise ToolkitError(f"{path}: is a directory, not a checkpoint") from None
    except (OSError, EOFError) as exc:
        raise ToolkitError(f"{path}: not a gzip'd neat-python checkpoint ({exc})") from None
    return b"".join(chunks)


def restore_checkpoint(path: str | os.PathLike[str], seed: int | None = None) -> tuple[neat.Population, dict[str, Any]]:
    """(population ready to continue, toolkit run metadata) from a checkpoint written by a run.

    Mirrors `neat.Checkpointer.restore_checkpoint` (random state, innovation tracker), with the
    restricted unpickler. The saved config object is reused as is (not re-parsed from text): it
    carries the node indexer and innovation counter the uninterrupted run would have continued with.
    """
    path = Path(path)
    raw = _inflate(path, LIMITS.max_file_bytes)
    try:
        obj = restricted_load(raw)
    except Exception as exc:
        raise ToolkitError(f"{path}: cannot load checkpoint: {exc}") from None
    if not (isinstance(obj, tuple) and len(obj) == 5):
        raise ToolkitError(f"{path}: not a neat-python checkpoint (unexpected contents)")
    generation, config, population, species_set, rndstate = obj
    if not isinstance(config, neat.Config) or not isinstance(population, dict):
        raise ToolkitError(f"{path}: not a neat-python checkpoint (no config/population)")
    # The genomes resume evolution and are scored by the simulator: the same checks as every command's.
    for key, genome in population.items():
        validate_genome(genome, config, bool(config.genome_config.feed_forward), source=f"{path}: genome {key}")
    meta = getattr(config, "toolkit_run", None)
    if not isinstance(meta, dict):
        raise ToolkitError(f"{path}: checkpoint was not written by `toolkit evolve` (no run metadata)")
    del config.toolkit_run
    tracker = getattr(config.genome_config, "innovation_tracker", None)
    # Population() would reseed `random` from config.seed; ours never sets it, the state below wins.
    config.seed = None
    random.setstate(rndstate)
    pop = neat.Population(config, (population, species_set, generation))
    if tracker is not None:
        pop.reproduction.innovation_tracker = tracker
        config.genome_config.innovation_tracker = tracker
    return pop, meta


def latest_checkpoint(directory: str | os.PathLike[str]) -> Path | None:
    """Newest checkpoint in `directory` by generation number (None if there is none)."""
    best: tuple[int, Path] | None = None
    for p in Path(directory).glob(f"{CHECKPOINT_PREFIX}*"):
        suffix = p.name[len(CHECKPOINT_PREFIX):]
        if suffix.isdigit() and (best is None or int(suffix) > best[0]):
            best = (int(suffix), p)
    return None if best is None else best[1]
