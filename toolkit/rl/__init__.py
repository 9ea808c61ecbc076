"""Reinforcement learning on top of evolution (optional extra `[rl]`: torch + stable-baselines3).

* `toolkit.rl.graph` — a pruned NEAT genome as a torch `nn.Module` with the *same* sparse graph
  (node by node in neat-python's order, float64), its equivalence check against neat-python's
  `activate`, and the exact write-back of trained parameters into a copy of the genome.
* `toolkit.rl.ppo` — `toolkit finetune`: SB3 PPO whose Gaussian mean is that module.
* `toolkit.rl.sac` — `toolkit baseline sac`: SB3 SAC with a 3 x 256 MLP, the dense deep-RL baseline.
* `toolkit.rl.policies` — `load_rl_policy(path)`: a saved SAC policy as `policy(obs) -> action`
  with `reset()`, for `toolkit eval`; loads through torch's weights-only unpickler.

Nothing in this package imports torch at module import time except the modules that need it, and the
core toolkit never imports them: `toolkit --help` and every non-RL command run without torch.
"""

from __future__ import annotations

from toolkit.errors import ToolkitError

INSTALL_HINT = (
    "install the optional RL extra: pip install -e '.[rl]' --extra-index-url https://download.pytorch.org/whl/cpu "
    "(CPU-only torch; `make install` does it unless RL=0)"
)


def require_rl() -> None:
    """Raise a one-line `ToolkitError` when torch or stable-baselines3 is missing."""
    missing = []
    for mod in ("torch", "stable_baselines3"):
        try:
            __import__(mod)
        except ImportError:
            missing.append(mod.replace("_", "-"))
    if missing:
        raise ToolkitError(f"{' and '.join(missing)} not installed: {INSTALL_HINT}")
