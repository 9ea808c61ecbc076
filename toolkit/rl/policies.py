"""Saved deep-RL policies as plain `policy(obs) -> action` controllers (for `toolkit eval` and plots).

File format (`rover-toolkit-rl-policy`, version 1), written by `toolkit baseline sac`: a
`torch.save` of a plain dict

    {"format", "format_version", "algorithm": "sac", "arch": {"num_inputs", "num_outputs",
     "hidden": [256, 256, 256], "activation": "relu", "squash": "tanh"}, "state_dict": {name: tensor},
     "scenario", "layout": SensorLayout.to_dict(), "max_time_s", "control_dt", "action_low",
     "action_high", "seed", "steps", "command", "created", "toolkit_version", "versions"}

holding only tensors and builtins, so `load_rl_policy` reads it with `torch.load(weights_only=True)`:
torch's restricted unpickler, which runs nothing from the file (the same rule as the champion
bundle's safe loader). SB3's own `.zip` (saved beside it for resuming training) unpickles code
objects and is never opened here.

The deterministic action is SB3's: float32 observation -> 3 x (Linear, ReLU) -> Linear (mu) -> tanh,
then SB3's `unscale_action` to the action box; `RLPolicy(obs)` returns exactly what
`SAC.predict(obs, deterministic=True)` returns (tests/rl check it), as float64.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.errors import ToolkitError

POLICY_FORMAT = "rover-toolkit-rl-policy"
POLICY_FORMAT_VERSION = 1
POLICY_FILE = "sac_policy.pt"


class RLPolicy:
    """A dense MLP policy loaded from a policy file; `reset()` is a no-op (no state)."""

    def __init__(self, data: dict[str, Any], source: str = "policy") -> None:
        import torch
        from torch import nn

        arch = data["arch"]
        if arch.get("activation") != "relu" or arch.get("squash") != "tanh":
            raise ToolkitError(f"{source}: unsupported policy architecture {arch!r}")
        sizes = [int(arch["num_inputs"]), *[int(h) for h in arch["hidden"]]]
        layers: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:], strict=True):
            layers += [nn.Linear(a, b), nn.ReLU()]
        self.latent = nn.Sequential(*layers)
        self.mu = nn.Linear(sizes[-1], int(arch["num_outputs"]))
        sd = data["state_dict"]
        try:
            self.latent.load_state_dict({k[len("latent_pi."):]: v for k, v in sd.items() if k.startswith("latent_pi.")})
            self.mu.load_state_dict({k[len("mu."):]: v for k, v in sd.items() if k.startswith("mu.")})
        except (RuntimeError, KeyError) as exc:
            raise ToolkitError(f"{source}: weights do not fit the architecture ({exc})") from None
        self.latent.eval()
        self.mu.eval()
        self.data = data
        self.algorithm = str(data.get("algorithm", "?"))
        self.scenario = str(data["scenario"])
        self.layout: dict[str, Any] = dict(data["layout"])
        self.max_time_s = float(data["max_time_s"])
        self.control_dt = float(data.get("control_dt", 0.1))
        self.num_inputs = sizes[0]
        self.num_outputs = int(arch["num_outputs"])
        self.low = np.asarray(data.get("action_low", [-1.0] * self.num_outputs), dtype=np.float64)
        self.high = np.asarray(data.get("action_high", [1.0] * self.num_outputs), dtype=np.float64)
        self.source = source
        self._torch = torch

    @property
    def weights(self) -> int:
        return sum(p.numel() for p in [*self.latent.parameters(), *self.mu.parameters()])

    def reset(self) -> None:
        pass

    def __call__(self, obs: Any) -> np.ndarray:
        torch = self._torch
        x = torch.as_tensor(np.asarray(obs, dtype=np.float64).reshape(1, -1)).float()
        if x.shape[1] != self.num_inputs:
            raise ValueError(f"{self.source}: expected {self.num_inputs} observations, got {x.shape[1]}")
        with torch.no_grad():
            a = torch.tanh(self.mu(self.latent(x))).numpy().reshape(-1)
        # SB3's unscale_action, with its dtypes (float32 action, float64 bounds)
        return np.asarray(self.low + (0.5 * (a + 1.0) * (self.high - self.low)), dtype=np.float64)

    def layers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(weight [out, in], bias [out]) float32 arrays of each Linear layer, mu last."""
        lins = [m for m in self.latent if hasattr(m, "weight")] + [self.mu]
        return [(m.weight.detach().numpy().copy(), m.bias.detach().numpy().copy()) for m in lins]


def _resolve(path: str | Path) -> Path:
    p = Path(path)
    if p.is_dir():
        p = p / POLICY_FILE
    return p


def is_rl_policy_file(path: str | Path) -> bool:
    """True when `path` (or DIR/sac_policy.pt) looks like a policy file (a torch zip, not a pickle)."""
    p = _resolve(path)
    try:
        with open(p, "rb") as f:
            return f.read(4) == b"PK\x03\x04"
    except OSError:
        return False


def load_rl_policy(path: str | Path) -> RLPolicy:
    """Load a policy file (or DIR containing sac_policy.pt) through torch's weights-only unpickler."""
    from toolkit.rl import require_rl

    require_rl()
    import torch

    p = _resolve(path)
    if not p.exists():
        raise ToolkitError(f"{path}: no such policy file")
    try:
        data = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # refused global, corrupt zip, not a torch file
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        why = next((ln for ln in lines if "Unsupported global" in ln or "unsupported" in ln.lower()),
                   lines[0] if lines else type(exc).__name__)
        raise ToolkitError(f"{p}: not a loadable RL policy file (refused by torch's weights-only loader, nothing "
                           f"in it was run: {why[:300]})") from None
    if not isinstance(data, dict) or data.get("format") != POLICY_FORMAT:
        raise ToolkitError(f"{p}: not an RL policy file (expected format {POLICY_FORMAT!r})")
    if data.get("format_version") != POLICY_FORMAT_VERSION:
        raise ToolkitError(f"{p}: policy format_version {data.get('format_version')!r} is not supported")
    missing = [k for k in ("arch", "state_dict", "scenario", "layout", "max_time_s") if k not in data]
    if missing:
        raise ToolkitError(f"{p}: policy file is missing {', '.join(missing)}")
    return RLPolicy(data, source=str(p))


def save_sac_policy(path: str | Path, model: Any, *, scenario: str, layout: dict[str, Any], max_time_s: float,
                    control_dt: float, seed: int, steps: int, command: str, extra: dict[str, Any] | None = None) -> Path:
    """Write the deterministic actor of an SB3 SAC model as a policy file (atomic)."""
    import os
    import tempfile

    import stable_baselines3
    import torch

    from toolkit import __version__

    actor = model.policy.actor
    hidden = [m.out_features for m in actor.latent_pi if hasattr(m, "out_features")]
    sd = {k: v.detach().cpu().clone() for k, v in actor.state_dict().items()
          if k.startswith("latent_pi.") or k.startswith("mu.")}
    data = {
        "format": POLICY_FORMAT, "format_version": POLICY_FORMAT_VERSION, "algorithm": "sac",
        "arch": {"num_inputs": int(actor.mu.in_features if not hidden else actor.latent_pi[0].in_features),
                 "num_outputs": int(actor.mu.out_features), "hidden": hidden, "activation": "relu", "squash": "tanh"},
        "state_dict": sd, "scenario": scenario, "layout": layout, "max_time_s": float(max_time_s),
        "control_dt": float(control_dt),
        "action_low": [float(x) for x in model.action_space.low], "action_high": [float(x) for x in model.action_space.high],
        "seed": int(seed), "steps": int(steps), "command": command,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"), "toolkit_version": __version__,
        "versions": {"torch": str(torch.__version__), "stable_baselines3": str(stable_baselines3.__version__)},
        **(extra or {}),
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        torch.save(data, tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


# ---- evaluation with toolkit eval's table -----------------------------------------------------------
_POLICY_CACHE: dict[tuple[str, int, int], RLPolicy] = {}


def cached_policy(path: str | Path) -> RLPolicy:
    """One load per policy file per process: `toolkit eval --sac` checks, titles and runs the same file,
    and pool workers load it once. Keyed by the resolved path and the file's mtime and size, so a
    policy retrained in place is loaded afresh; a missing file raises what `load_rl_policy` raises."""
    p = _resolve(path)
    try:
        st = p.stat()
    except OSError:
        return load_rl_policy(path)
    key = (str(p), st.st_mtime_ns, st.st_size)
    pol = _POLICY_CACHE.get(key)
    if pol is None:
        pol = _POLICY_CACHE.setdefault(key, load_rl_policy(path))
    return pol


def run_rl_trial(env: Any, path: str, seed: int, keep_trajectory: bool) -> dict[str, Any]:
    """One held-out episode of the policy at `path`, as a `toolkit.evaluate` episode record."""
    import torch

    from toolkit.evaluate import _episode_record
    from toolkit.evaluators import run_policy_episode

    torch.set_num_threads(1)
    return _episode_record(run_policy_episode(env, cached_policy(path), seed), keep_trajectory)


def check_compatible(policy: RLPolicy, scenario: str, layout: dict[str, Any]) -> None:
    """The policy must read the same sensor layout in the same scenario as the champion it sits next to."""
    if policy.scenario != scenario:
        raise ToolkitError(f"{policy.source}: trained for scenario {policy.scenario!r}, not {scenario!r}")
    names = [s.get("name") for s in layout.get("inputs", [])]
    mine = [s.get("name") for s in policy.layout.get("inputs", [])]
    if names != mine:
        raise ToolkitError(f"{policy.source}: trained on sensor layout {policy.layout.get('name')!r} "
                           f"({len(mine)} inputs), the champion reads {layout.get('name')!r} ({len(names)} inputs)")
    # same names, other meaning: LIDAR inputs over another full scale, or proximity against range
    from sim.layout import lidar_meaning_differences

    differ = lidar_meaning_differences(policy.layout, layout)
    if differ:
        key, (theirs, ours) = next(iter(differ.items()))
        raise ToolkitError(f"{policy.source}: trained with LIDAR {key} {theirs!r}, the champion's layout "
                           f"{layout.get('name')!r} has {ours!r}")


def evaluate_rl_policy(path: str | Path, trials: int = 50, seed: int = 0, workers: int = 1,
                       max_time_s: float | None = None, layout: dict[str, Any] | None = None,
                       scenario: str | None = None, seeds: list[int] | None = None,
                       keep_trajectories: int = 0) -> dict[str, Any]:
    """The policy on `toolkit eval`'s held-out seeds: one table row (`toolkit.evaluate.summarise`).

    Same seeds, env spec and columns as `toolkit eval CHAMPION --trials N --seed S`, so the row sits
    next to the champion's and the heuristic's.
    """
    from toolkit.evaluate import summarise
    from toolkit.evaluators import EnvSpec, _context, heldout_seeds

    policy = cached_policy(path)
    if layout is not None:
        check_compatible(policy, scenario or policy.scenario, layout)
    spec = EnvSpec(scenario or policy.scenario, layout or policy.layout,
                   max_time_s=float(max_time_s if max_time_s is not None else policy.max_time_s),
                   control_dt=policy.control_dt)
    seeds = list(seeds) if seeds is not None else heldout_seeds(seed, trials)
    trials = len(seeds)
    p = str(_resolve(path))
    tasks = [(p, s, i < keep_trajectories) for i, s in enumerate(seeds)]
    if min(workers, trials) > 1:
        with _context().Pool(min(workers, trials), initializer=_init_env, initargs=(spec,)) as pool:
            episodes = pool.map(_pool_trial, tasks, chunksize=1)
    else:
        env = spec.make()
        try:
            episodes = [run_rl_trial(env, *t) for t in tasks]
        finally:
            env.close()
    return {"row": summarise(episodes), "episodes": [{"seed": s, **e} for s, e in zip(seeds, episodes, strict=True)],
            "seeds": seeds, "max_time_s": spec.max_time_s, "scenario": spec.scenario}


_WORKER_ENV: dict[str, Any] = {}


def _init_env(spec: Any) -> None:
    _WORKER_ENV["env"] = spec.make()


def _pool_trial(task: tuple[str, int, bool]) -> dict[str, Any]:
    return run_rl_trial(_WORKER_ENV["env"], *task)


def add_rl_row(report: Any, name: str, path: str | Path, workers: int = 1,
               title: str | None = None) -> dict[str, Any]:
    """Add a row `name` for the policy at `path` to a `toolkit.evaluate.EvalReport`, on its very seeds.

    Same held-out seeds, episode length, scenario and sensor layout as the champion's row (a policy
    trained on another layout is refused). Each trial record gets the policy's episode under `name`.
    """
    layout = report.champion_layout()
    policy = cached_policy(path)  # for the title; evaluate_rl_policy checks it against the layout
    keep = 1 if report.trials and "trajectory" in report.trials[0]["champion"] else 0
    res = evaluate_rl_policy(path, workers=workers, max_time_s=report.max_time_s, layout=layout,
                             scenario=report.scenario, seeds=list(report.seeds), keep_trajectories=keep)
    if title is None:
        hidden = [int(h) for h in policy.data["arch"]["hidden"]]
        title = f"{policy.algorithm.upper()} MLP {' x '.join(map(str, hidden))}" if hidden else policy.algorithm
    return report.add_row(name, title, res["episodes"])
