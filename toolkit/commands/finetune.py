"""Fine-tune an evolved champion with PPO, keeping its topology: the sparse NEAT graph is the policy mean.

Needs the optional `[rl]` extra (torch, stable-baselines3). The champion is pruned, turned into a
float64 torch module with the same nodes, links and activations, checked against neat-python's
activate (1e-12 relative), trained with PPO on training-side maps with the scenario's fitness reward,
and written back into a copy of the genome as a new champion bundle that `toolkit eval`, `export`,
`verify` and `sitl` take like any other (docs/rl.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("champion", type=Path, metavar="CHAMPION", help="champion bundle (feed-forward) to fine-tune")
    p.add_argument("--scenario", default=None, help="scenario to train in (default: the champion's; must match it)")
    p.add_argument("--steps", type=int, default=50_000, metavar="N", help="environment steps of PPO (default 50000)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of PPO and of the training maps (default 0)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="writes DIR/champion.pkl, finetune.json, progress.csv, episodes.csv")
    p.add_argument("--lr", type=float, default=3e-5, metavar="LR",
                   help="Adam learning rate of the NEAT graph's weights, biases, responses and the log std (default 3e-5)")
    p.add_argument("--vf-lr", type=float, default=3e-4, metavar="LR", dest="vf_lr",
                   help="learning rate of the separate value network (default 3e-4)")
    p.add_argument("--log-std-init", type=float, default=-1.6, metavar="X", dest="log_std_init",
                   help="initial log std of the Gaussian policy (default -1.6: std 0.2 on actions in [-1, 1])")
    p.add_argument("--n-steps", type=int, default=2048, metavar="N", dest="n_steps", help="rollout length (default 2048)")
    p.add_argument("--batch-size", type=int, default=64, metavar="N", dest="batch_size", help="minibatch (default 64)")
    p.add_argument("--n-epochs", type=int, default=10, metavar="N", dest="n_epochs", help="epochs per rollout (default 10)")
    p.add_argument("--gamma", type=float, default=0.99, help="discount (default 0.99)")
    p.add_argument("--gae-lambda", type=float, default=0.95, dest="gae_lambda", help="GAE lambda (default 0.95)")
    p.add_argument("--clip-range", type=float, default=0.1, dest="clip_range", help="PPO clip range (default 0.1)")
    p.add_argument("--target-kl", type=float, default=0.02, dest="target_kl",
                   help="stop an update's epochs past 1.5 x this KL (default 0.02; 0 = never)")
    p.add_argument("--critic-warmup", type=int, default=None, metavar="N", dest="critic_warmup",
                   help="first N steps train only the value network (default: one rollout, --n-steps)")
    p.add_argument("--reward-scale", type=float, default=0.01, dest="reward_scale",
                   help="PPO reward = env fitness reward x this (default 0.01)")
    p.add_argument("--max-time", type=float, default=None, metavar="SECONDS", dest="max_time_s",
                   help="simulated seconds per episode (default: what the champion trained with)")
    p.add_argument("--validation-episodes", type=int, default=5, metavar="V", dest="validation_episodes",
                   help="score parent and result on V fixed training-side maps (default 5; 0 = skip)")
    p.add_argument("--check-vectors", type=int, default=1000, metavar="N", dest="check_vectors",
                   help="random input vectors for the torch == neat-python check (default 1000)")
    p.add_argument("--check-steps", type=int, default=500, metavar="N", dest="check_steps",
                   help="recorded simulator steps for the same check (default 500)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from toolkit.paths import writable_dir
    from toolkit.rl import require_rl

    writable_dir(args.out, "--out")
    require_rl()
    from toolkit.rl.ppo import FinetuneOptions, finetune

    opts = FinetuneOptions(
        champion=args.champion, out=args.out, scenario=args.scenario, steps=args.steps, seed=args.seed, lr=args.lr,
        vf_lr=args.vf_lr, log_std_init=args.log_std_init, n_steps=args.n_steps, batch_size=args.batch_size,
        n_epochs=args.n_epochs, gamma=args.gamma, gae_lambda=args.gae_lambda, clip_range=args.clip_range,
        target_kl=args.target_kl if args.target_kl and args.target_kl > 0 else None,
        critic_warmup=args.critic_warmup, reward_scale=args.reward_scale, max_time_s=args.max_time_s,
        validation_episodes=args.validation_episodes, check_vectors=args.check_vectors,
        check_steps=args.check_steps, progress=not args.no_progress,
    )
    finetune(opts, log=lambda m: print(m, flush=True))
    return 0
