"""`toolkit baseline sac`: the deep-RL baseline of the research, SB3 SAC with a 3 x 256 MLP.

Same environment, sensor layout, episode length and reward as evolution and fine-tuning (the env's
fitness reward x `reward_scale`, training-side maps from `toolkit.rl.envs`'s seed stream). Writes

* `DIR/sac_policy.pt` — the deterministic actor as a policy file (`toolkit.rl.policies`: loads with
  torch's weights-only unpickler; `load_rl_policy` turns it into `policy(obs) -> action`);
* `DIR/sac_model.zip` — SB3's full model (actor, critics, optimiser state) to resume training with
  `SAC.load`; it contains pickled code objects, so the toolkit itself never opens it;
* `DIR/baseline.json` (options, validation episodes, timings), `DIR/progress.csv` (SB3's stats),
  `DIR/episodes.csv` (one row per training episode).
"""

from __future__ import annotations

import json
import shlex
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from toolkit.errors import ToolkitError
from toolkit.option_checks import check_rules, rules


@dataclass
class SacOptions:
    out: Path
    scenario: str = "indoor"
    steps: int = 50_000
    seed: int = 0
    lr: float = 3e-4
    hidden: tuple[int, ...] = (256, 256, 256)
    batch_size: int = 256
    buffer_size: int = 300_000
    learning_starts: int = 1000
    gamma: float = 0.99
    tau: float = 0.005
    train_freq: int = 1
    gradient_steps: int = 1
    reward_scale: float = 0.01
    max_time_s: float | None = None
    like: Path | None = None  # take layout and episode length from this champion bundle
    validation_episodes: int = 5
    progress: bool = True

    def validate(self) -> None:
        check_rules(self, (
            *rules("at least 1", "steps", "batch_size", "buffer_size"),
            ("train_freq", "SacOptions.train_freq", lambda v: v >= 1, "at least 1"),  # no CLI flag
            *rules("non-negative", "seed", "learning_starts", "validation_episodes"),
            *rules("positive", "lr", "reward_scale"),
            *rules("positive", "max_time_s", optional=True),
        ))
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ToolkitError(f"--hidden must be positive layer widths, got {self.hidden}")

    def command(self, max_time_s: float) -> str:
        parts = ["toolkit", "baseline", "sac", "--scenario", self.scenario, "--steps", str(self.steps),
                 "--seed", str(self.seed), "--lr", repr(self.lr), "--hidden", ",".join(map(str, self.hidden)),
                 "--batch-size", str(self.batch_size), "--buffer-size", str(self.buffer_size),
                 "--learning-starts", str(self.learning_starts), "--reward-scale", repr(self.reward_scale),
                 "--max-time", repr(max_time_s), "--out", str(self.out)]
        if self.like is not None:
            parts += ["--like", str(self.like)]
        return shlex.join(parts)


def train_sac(opts: SacOptions, log: Any = print) -> dict[str, Any]:
    """Train SAC (module doc); returns the summary also written to DIR/baseline.json."""
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.logger import configure

    from toolkit.evaluators import EnvSpec, run_policy_episode, validation_seeds
    from toolkit.rl.callbacks import ProgressAndEpisodes
    from toolkit.rl.envs import EpisodeLog, TrainingEnv
    from toolkit.rl.policies import load_rl_policy, save_sac_policy
    from toolkit.rl.ppo import setup_torch
    from toolkit.spec import scenario_max_time

    opts.validate()
    setup_torch(opts.seed)
    t0 = time.time()
    if opts.like is not None:
        from toolkit.bundle import ChampionBundle

        like = ChampionBundle.load(opts.like)
        if like.scenario != opts.scenario:
            raise ToolkitError(f"--like {opts.like}: champion is for scenario {like.scenario!r}, not {opts.scenario!r}")
        layout = dict(like.layout)
        default_time = like.trained_max_time_s
    else:
        from sim.layout import make_layout

        try:
            layout = make_layout(opts.scenario).to_dict()
        except Exception as exc:
            raise ToolkitError(f"unknown scenario {opts.scenario!r} ({exc})") from None
        default_time = scenario_max_time(opts.scenario)
    max_time_s = float(opts.max_time_s) if opts.max_time_s is not None else default_time
    spec = EnvSpec(opts.scenario, layout, max_time_s=max_time_s)
    out = Path(opts.out)
    out.mkdir(parents=True, exist_ok=True)
    episodes = EpisodeLog()
    env = TrainingEnv(spec, opts.seed, opts.reward_scale, episodes)
    model = SAC(
        "MlpPolicy", env, learning_rate=opts.lr, buffer_size=min(opts.buffer_size, max(opts.steps, 1)),
        learning_starts=opts.learning_starts, batch_size=opts.batch_size, tau=opts.tau, gamma=opts.gamma,
        train_freq=opts.train_freq, gradient_steps=opts.gradient_steps,
        policy_kwargs={"net_arch": list(opts.hidden)}, seed=opts.seed, device="cpu", verbose=0,
    )
    model.set_logger(configure(str(out), ["csv"]))
    weights = sum(p.numel() for n, p in model.policy.actor.named_parameters()
                  if n.startswith("latent_pi.") or n.startswith("mu."))
    log(f"SAC on {opts.scenario} ({layout.get('name')}, {len(layout['inputs'])} inputs, {max_time_s:g} s episodes): "
        f"actor {' x '.join(map(str, opts.hidden))} MLP, {weights} deployed weights; {opts.steps} steps")
    cb = ProgressAndEpisodes(opts.steps, episodes, out / "episodes.csv", progress=opts.progress, desc="sac")
    t_train = time.time()
    model.learn(total_timesteps=opts.steps, callback=cb, log_interval=1)
    train_s = time.time() - t_train
    env.close()
    command = opts.command(max_time_s)
    model.save(out / "sac_model.zip")
    policy_path = save_sac_policy(out / "sac_policy.pt", model, scenario=opts.scenario, layout=layout,
                                  max_time_s=max_time_s, control_dt=spec.control_dt, seed=opts.seed,
                                  steps=int(model.num_timesteps), command=command,
                                  extra={"reward_scale": opts.reward_scale})
    policy = load_rl_policy(policy_path)  # it must load through the weights-only loader

    vseeds = validation_seeds(opts.seed, opts.validation_episodes) if opts.validation_episodes else []
    val = []
    if vseeds:
        venv = spec.make()
        try:
            for s in vseeds:
                r = run_policy_episode(venv, policy, s)
                val.append({"seed": int(s), "fitness": float(r.fitness), "success": bool(r.success),
                            "collisions": int(r.collisions), "steps": int(r.steps)})
        finally:
            venv.close()
        log(f"SAC on {len(vseeds)} validation maps: mean fitness {sum(v['fitness'] for v in val) / len(val):.1f}, "
            f"{sum(v['success'] for v in val)}/{len(val)} successes")
    summary = {
        "format": "rover-toolkit-baseline", "algorithm": "sac", "policy": str(policy_path),
        "model": str(out / "sac_model.zip"), "command": command,
        "options": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(opts).items()},
        "scenario": opts.scenario, "layout": layout.get("name"), "max_time_s": max_time_s,
        "timesteps": int(model.num_timesteps), "training_episodes": len(episodes.rows),
        "train_seconds": train_s, "total_seconds": time.time() - t0, "deployed_weights": int(weights),
        "validation_seeds": vseeds, "validation": val,
        "validation_mean": sum(v["fitness"] for v in val) / len(val) if val else None,
        "versions": {"torch": str(torch.__version__), "stable_baselines3": str(__import__("stable_baselines3").__version__)},
    }
    (out / "baseline.json").write_text(json.dumps(summary, indent=1, allow_nan=False) + "\n")
    log(f"wrote {policy_path} ({model.num_timesteps} steps, {len(episodes.rows)} training episodes, {train_s:.0f} s), "
        f"{out / 'sac_model.zip'}, {out / 'baseline.json'}, {out / 'progress.csv'}, {out / 'episodes.csv'}")
    return summary
