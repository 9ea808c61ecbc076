"""`toolkit finetune`: PPO fine-tuning of an evolved champion, whose own sparse graph is the policy mean.

Pipeline (each step fails with one clear line rather than writing a doubtful champion):

1. Load the champion through the safe loader (`ChampionBundle.load`), prune it with codegen and build
   `NeatGraphModule` (refuses recurrent genomes).
2. Check the module against neat-python's `activate` on random vectors within the sensor ranges and
   on observations recorded in the simulator (the champion driving, a training-side map): every
   output within 1e-12 relative (absolute below 1; `graph.DEFAULT_RTOL`) or fine-tuning does not start.
3. SB3 PPO with `NeatActorCriticPolicy`: Gaussian policy, mean = the module (float64 inside, float32
   for the distribution), a state-independent log std, and a *separate* value network (2 x 64 tanh,
   float32) with its own, higher learning rate. The first `critic_warmup` steps train only the
   value network, so the champion is not pushed around by advantages of an untrained critic.
   Reward = the env's fitness reward x `reward_scale` (`toolkit.rl.envs`).
4. Write the trained parameters back into a copy of the genome (exact floats), check neat-python on
   the new genome against the trained module again, score parent and child on the same fixed
   validation maps, and save a new champion bundle plus `finetune.json` (provenance, hyperparameters,
   equivalence errors, validation before/after), `progress.csv` (SB3's per-update stats) and
   `episodes.csv` (one row per training episode).

Deterministic for a seed: torch single-threaded, `torch.manual_seed`, SB3's `seed`, and the
environment's seed stream (`toolkit.rl.envs`).
"""

from __future__ import annotations

import hashlib
import json
import shlex
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import get_flattened_obs_dim
from torch import nn

from toolkit.errors import ToolkitError
from toolkit.option_checks import check_rules, rules
from toolkit.rl.graph import (
    NeatGraphModule,
    UnsupportedGenome,
    check_equivalence,
    layout_ranges,
    out_of_range,
    program_for,
    random_vectors,
    write_back,
)


def setup_torch(seed: int) -> None:
    """Single-threaded, seeded torch: the same seed gives the same weights."""
    torch.set_num_threads(1)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # only settable before the first parallel work; harmless afterwards
        pass
    torch.manual_seed(int(seed))


class NeatActorCriticPolicy(ActorCriticPolicy):
    """SB3 actor-critic policy: mean = `NeatGraphModule` (fixed sparse graph), separate MLP critic.

    Overrides every method that would push observations through SB3's float32 preprocessing into a
    shared extractor: the actor sees the float64 observation exactly as neat-python would.
    """

    def __init__(self, observation_space: Any, action_space: Any, lr_schedule: Any, *, program: Any,
                 lr_actor: float, lr_critic: float, vf_arch: tuple[int, ...] = (64, 64),
                 log_std_init: float = -1.6, **kwargs: Any) -> None:
        self._program = program
        self._lr_actor = float(lr_actor)
        self._lr_critic = float(lr_critic)
        self._vf_arch = tuple(int(h) for h in vf_arch)
        super().__init__(observation_space, action_space, lr_schedule, log_std_init=log_std_init, ortho_init=False,
                         **kwargs)

    def _build(self, lr_schedule: Any) -> None:
        action_dim = int(np.prod(self.action_space.shape))
        self.actor = NeatGraphModule(self._program)
        if self.actor.num_outputs != action_dim:
            raise UnsupportedGenome(f"the genome has {self.actor.num_outputs} outputs, the env takes {action_dim} actions")
        layers: list[nn.Module] = []
        last = get_flattened_obs_dim(self.observation_space)
        for h in self._vf_arch:
            layers += [nn.Linear(last, h), nn.Tanh()]
            last = h
        self.critic = nn.Sequential(*layers)
        self.value_net = nn.Linear(last, 1)
        for m in self.critic:
            if isinstance(m, nn.Linear):
                nn.init.orthogonal_(m.weight, gain=float(np.sqrt(2)))
                nn.init.zeros_(m.bias)
        nn.init.orthogonal_(self.value_net.weight, gain=1.0)
        nn.init.zeros_(self.value_net.bias)
        self.action_net = nn.Identity()
        self.log_std = nn.Parameter(torch.full((action_dim,), float(self.log_std_init), dtype=torch.float32))
        self.optimizer = self.optimizer_class(
            [{"params": [*self.actor.parameters(), self.log_std], "lr": self._lr_actor, "base_lr": self._lr_actor,
              "name": "actor"},
             {"params": [*self.critic.parameters(), *self.value_net.parameters()], "lr": self._lr_critic,
              "base_lr": self._lr_critic, "name": "critic"}],
            lr=self._lr_actor, **self.optimizer_kwargs)

    # -- the four entry points SB3's PPO uses ---------------------------------------------------------
    @staticmethod
    def _flat(obs: torch.Tensor) -> torch.Tensor:
        return obs.reshape(obs.shape[0], -1) if obs.dim() > 1 else obs.reshape(1, -1)

    def _mean(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor(self._flat(obs).to(torch.float64)).to(torch.float32)

    def _values(self, obs: torch.Tensor) -> torch.Tensor:
        return self.value_net(self.critic(self._flat(obs).to(torch.float32)))

    def get_distribution(self, obs: Any) -> Any:
        return self.action_dist.proba_distribution(self._mean(obs), self.log_std)

    def forward(self, obs: torch.Tensor, deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        dist = self.get_distribution(obs)
        actions = dist.get_actions(deterministic=deterministic)
        log_prob = dist.log_prob(actions)
        return actions.reshape((-1, *self.action_space.shape)), self._values(obs), log_prob

    def evaluate_actions(self, obs: Any, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        dist = self.get_distribution(obs)
        return self._values(obs), dist.log_prob(actions), dist.entropy()

    def predict_values(self, obs: Any) -> torch.Tensor:
        return self._values(obs)

    def set_actor_trainable(self, flag: bool) -> None:
        for p in [*self.actor.parameters(), self.log_std]:
            p.requires_grad_(flag)


class FinetunePPO(PPO):
    """PPO with per-group learning rates (actor low, critic higher) and a critic-only warm-up."""

    critic_warmup: int = 0

    def _update_learning_rate(self, optimizers: Any) -> None:
        warm = self.num_timesteps <= self.critic_warmup
        self.policy.set_actor_trainable(not warm)
        opts = optimizers if isinstance(optimizers, list) else [optimizers]
        for opt in opts:
            for group in opt.param_groups:
                group["lr"] = 0.0 if (warm and group.get("name") == "actor") else group["base_lr"]
                self.logger.record(f"train/lr_{group.get('name', 'group')}", group["lr"])


@dataclass
class FinetuneOptions:
    champion: Path
    out: Path
    scenario: str | None = None
    steps: int = 50_000
    seed: int = 0
    lr: float = 3e-5
    vf_lr: float = 3e-4
    log_std_init: float = -1.6
    n_steps: int = 2048
    batch_size: int = 64
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.1
    target_kl: float | None = 0.02
    max_grad_norm: float = 0.5
    critic_warmup: int | None = None  # default: one rollout (n_steps)
    reward_scale: float = 0.01
    max_time_s: float | None = None
    validation_episodes: int = 5
    check_vectors: int = 1000
    check_steps: int = 500
    progress: bool = True

    def validate(self) -> None:
        check_rules(self, (
            *rules("at least 1", "steps", "n_steps", "batch_size", "n_epochs"),
            *rules("non-negative", "seed", "validation_episodes", "check_vectors", "check_steps"),
            *rules("positive", "lr", "vf_lr", "reward_scale"),
            *rules("positive", "max_time_s", optional=True),
        ))

    def command(self, max_time_s: float) -> str:
        """The effective command line (every option spelled out), recorded in the new bundle."""
        parts = ["toolkit", "finetune", str(self.champion), "--scenario", str(self.scenario), "--steps", str(self.steps),
                 "--seed", str(self.seed), "--lr", repr(self.lr), "--vf-lr", repr(self.vf_lr),
                 "--log-std-init", repr(self.log_std_init), "--n-steps", str(self.n_steps),
                 "--batch-size", str(self.batch_size), "--n-epochs", str(self.n_epochs), "--gamma", repr(self.gamma),
                 "--gae-lambda", repr(self.gae_lambda), "--clip-range", repr(self.clip_range),
                 "--target-kl", "0" if self.target_kl is None else repr(self.target_kl),
                 "--critic-warmup", str(self.critic_warmup), "--reward-scale", repr(self.reward_scale),
                 "--max-time", repr(max_time_s), "--out", str(self.out)]
        return shlex.join(parts)


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def recorded_observations(genome: Any, config: Any, spec: Any, seed: int, steps: int) -> list[list[float]]:
    """Observations of one episode with neat-python's network driving (up to `steps`)."""
    from sim.episode import run_episode
    from toolkit.evaluators import NetworkPolicy

    if steps <= 0:
        return []
    env = spec.make()
    try:
        res = run_episode(env, NetworkPolicy(genome, config), seed, max_steps=steps)
    finally:
        env.close()
    return res.observations.tolist()


def validation_fitness(genome: Any, config: Any, spec: Any, seeds: list[int]) -> list[dict[str, Any]]:
    """Deterministic episodes of a genome on fixed maps (neat-python's network, outputs clipped)."""
    from toolkit.evaluators import NetworkPolicy, run_policy_episode

    env = spec.make()
    try:
        out = []
        for s in seeds:
            r = run_policy_episode(env, NetworkPolicy(genome, config), s)
            out.append({"seed": int(s), "fitness": float(r.fitness), "success": bool(r.success),
                        "collisions": int(r.collisions), "steps": int(r.steps)})
        return out
    finally:
        env.close()


def _mean(rows: list[dict[str, Any]]) -> float | None:
    return sum(r["fitness"] for r in rows) / len(rows) if rows else None


def finetune(opts: FinetuneOptions, log: Any = print) -> dict[str, Any]:
    """Run the whole fine-tuning (module doc); returns the summary also written to DIR/finetune.json."""
    from stable_baselines3.common.logger import configure

    from toolkit.bundle import ChampionBundle
    from toolkit.evaluators import EnvSpec, validation_seeds
    from toolkit.rl.callbacks import ProgressAndEpisodes
    from toolkit.rl.envs import EpisodeLog, TrainingEnv, episode_seed

    opts.validate()
    setup_torch(opts.seed)
    t0 = time.time()
    parent = ChampionBundle.load(opts.champion)
    scenario = opts.scenario or parent.scenario
    if scenario != parent.scenario:
        raise ToolkitError(f"{opts.champion}: champion was evolved for scenario {parent.scenario!r}, not {scenario!r}")
    opts.scenario = scenario
    if opts.critic_warmup is None:
        opts.critic_warmup = opts.n_steps
    config = parent.config()
    try:
        program = program_for(parent.genome, config.genome_config)
        module = NeatGraphModule(program)
    except UnsupportedGenome as exc:
        raise ToolkitError(f"{opts.champion}: {exc}") from None
    except ValueError as exc:
        raise ToolkitError(f"{opts.champion}: cannot compile: {exc}") from None
    if module.num_outputs != 2:
        raise ToolkitError(f"{opts.champion}: the rover takes 2 actions, the genome has {module.num_outputs} outputs")
    max_time_s = float(opts.max_time_s) if opts.max_time_s is not None else parent.trained_max_time_s
    spec = EnvSpec(scenario, parent.layout, max_time_s=max_time_s)
    log(f"champion {opts.champion}: {len(program.nodes)} nodes, {program.num_links} links after pruning, "
        f"{module.num_parameters} trainable parameters (weights, biases, responses); scenario {scenario}, "
        f"{max_time_s:g} s episodes")

    # 1. equivalence with neat-python before training
    check_seed = episode_seed(opts.seed, 10**9)  # a training-side map no training episode uses first
    vectors = random_vectors(program, opts.check_vectors, opts.seed, layout_ranges(parent.layout))
    recorded = recorded_observations(parent.genome, config, spec, check_seed, opts.check_steps)
    eq_random = check_equivalence(module, parent.network(config), vectors)
    eq_recorded = check_equivalence(module, parent.network(config), recorded)
    log(f"torch module vs neat-python: random {eq_random.summary()}; recorded {eq_recorded.summary()}")
    if not (eq_random.ok and eq_recorded.ok):
        raise ToolkitError("the torch module does not reproduce neat-python's activate within "
                           f"{eq_random.rtol:g} relative ({eq_random.failures + eq_recorded.failures} outputs off); "
                           "not fine-tuning")

    # 2. parent on the validation maps
    vseeds = validation_seeds(opts.seed, opts.validation_episodes) if opts.validation_episodes else []
    before = validation_fitness(parent.genome, config, spec, vseeds)
    if before:
        log(f"parent on {len(vseeds)} validation maps: mean fitness {_mean(before):.1f}, "
            f"{sum(r['success'] for r in before)}/{len(before)} successes")

    # 3. PPO
    out = Path(opts.out)
    out.mkdir(parents=True, exist_ok=True)
    episodes = EpisodeLog()
    env = TrainingEnv(spec, opts.seed, opts.reward_scale, episodes)
    model = FinetunePPO(
        NeatActorCriticPolicy, env,
        learning_rate=opts.lr, n_steps=opts.n_steps, batch_size=min(opts.batch_size, opts.n_steps),
        n_epochs=opts.n_epochs, gamma=opts.gamma, gae_lambda=opts.gae_lambda, clip_range=opts.clip_range,
        ent_coef=0.0, vf_coef=0.5, max_grad_norm=opts.max_grad_norm, target_kl=opts.target_kl,
        policy_kwargs={"program": program, "lr_actor": opts.lr, "lr_critic": opts.vf_lr,
                       "log_std_init": opts.log_std_init},
        seed=opts.seed, device="cpu", verbose=0,
    )
    model.critic_warmup = int(opts.critic_warmup)
    model.set_logger(configure(str(out), ["csv"]))
    # The module SB3 trains starts from exactly the champion's numbers.
    actor: NeatGraphModule = model.policy.actor
    if actor.parameter_lists() != module.parameter_lists():
        raise ToolkitError("internal error: the PPO actor does not start from the champion's parameters")
    cb = ProgressAndEpisodes(opts.steps, episodes, out / "episodes.csv", progress=opts.progress, desc="finetune")
    t_train = time.time()
    model.learn(total_timesteps=opts.steps, callback=cb)
    train_s = time.time() - t_train
    env.close()

    # 4. write back, re-check, validate, save
    try:
        genome = write_back(actor, parent.genome)
    except ValueError as exc:
        raise ToolkitError(str(exc)) from None
    new_program = program_for(genome, config.genome_config)
    from toolkit.bundle import make_network

    new_net = make_network(genome, config)
    eq_after_random = check_equivalence(actor, new_net, vectors)
    eq_after_recorded = check_equivalence(actor, new_net, recorded)
    log(f"after write-back, neat-python vs trained module: random {eq_after_random.summary()}; "
        f"recorded {eq_after_recorded.summary()}")
    if not (eq_after_random.ok and eq_after_recorded.ok) or new_program.num_links != program.num_links:
        raise ToolkitError("the written-back genome does not compute what the trained module computes; nothing written")
    after = validation_fitness(genome, config, spec, vseeds)
    if after:
        log(f"fine-tuned on the same {len(vseeds)} validation maps: mean fitness {_mean(after):.1f}, "
            f"{sum(r['success'] for r in after)}/{len(after)} successes")
    fitness = _mean(after) if after else float(parent.fitness)
    genome.fitness = float(fitness)
    parent_sha = _sha256(opts.champion)
    command = (opts.command(max_time_s) + f" # parent sha256 {parent_sha} fitness {float(parent.fitness)!r} "
               f"scenario {parent.scenario} seed {parent.seed}")
    bundle = ChampionBundle(genome=genome, config_text=parent.config_text, layout=parent.layout, scenario=scenario,
                            seed=int(opts.seed), fitness=float(fitness), feed_forward=True,
                            generations=int(parent.generations), command=command)
    champion_path = bundle.save(out / "champion.pkl")
    ChampionBundle.load(champion_path)  # it must load through the safe loader

    weights0, biases0, resp0 = module.parameter_lists()
    weights1, biases1, resp1 = actor.parameter_lists()
    changes = [abs(a - b) for a, b in zip(weights0 + biases0 + resp0, weights1 + biases1 + resp1, strict=True)]
    summary = {
        "format": "rover-toolkit-finetune",
        "champion": str(champion_path),
        "parent": {"path": str(opts.champion), "sha256": parent_sha, "fitness": float(parent.fitness),
                   "seed": parent.seed, "scenario": parent.scenario, "command": parent.command},
        "options": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(opts).items()},
        "max_time_s": max_time_s,
        "command": command,
        "timesteps": int(model.num_timesteps),
        "training_episodes": len(episodes.rows),
        "train_seconds": train_s,
        "total_seconds": time.time() - t0,
        "parameters": module.num_parameters,
        "max_parameter_change": max(changes) if changes else 0.0,
        "out_of_config_range": out_of_range(genome, actor, config.genome_config),
        "log_std": model.policy.log_std.detach().tolist(),
        "equivalence_before": {"random": eq_random.to_dict(), "recorded": eq_recorded.to_dict()},
        "equivalence_after": {"random": eq_after_random.to_dict(), "recorded": eq_after_recorded.to_dict()},
        "validation_seeds": vseeds,
        "validation_before": before,
        "validation_after": after,
        "validation_mean_before": _mean(before),
        "validation_mean_after": _mean(after),
        "versions": {"torch": str(torch.__version__), "stable_baselines3": str(__import__("stable_baselines3").__version__)},
    }
    (out / "finetune.json").write_text(json.dumps(summary, indent=1, allow_nan=False) + "\n")
    log(f"wrote {champion_path} ({model.num_timesteps} steps, {len(episodes.rows)} training episodes, "
        f"{train_s:.0f} s; largest parameter change {summary['max_parameter_change']:.3g}), "
        f"{out / 'finetune.json'}, {out / 'progress.csv'}, {out / 'episodes.csv'}")
    return summary
