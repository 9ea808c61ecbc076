"""Train a deep-RL baseline on a scenario: SAC with a dense 3 x 256 MLP, the research's comparison point.

Needs the optional `[rl]` extra (torch, stable-baselines3). Same env, sensor layout, episode length
and reward (the env's fitness reward) as evolution; training-side maps only, so `toolkit eval`'s
held-out maps stay unseen. Writes DIR/sac_policy.pt (the deterministic actor, loaded with torch's
weights-only unpickler by `toolkit.rl.policies.load_rl_policy`), DIR/sac_model.zip (SB3's model, to
resume training), DIR/baseline.json, DIR/progress.csv and DIR/episodes.csv (docs/rl.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def _hidden(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"--hidden takes comma-separated layer widths, got {text!r}") from None
    if not sizes or min(sizes) < 1:
        raise argparse.ArgumentTypeError(f"--hidden takes positive layer widths, got {text!r}")
    return sizes


def add_parser(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="baseline", metavar="{sac,export}", required=True)
    _add_sac(sub.add_parser("sac", help="train SB3 SAC with a 3 x 256 MLP",
                            description="Train SB3 SAC (3 x 256 MLP actor and critics) on a scenario."))
    e = sub.add_parser("export", help="write a trained policy as dependency-free float32 C",
                       description="Write a SAC policy file as float32 C (the footprint template's dense MLP with "
                                   "the trained weights), check it on the host against the torch policy, print sizes.")
    e.add_argument("model", type=Path, metavar="MODEL", help="DIR from `toolkit baseline sac`, or DIR/sac_policy.pt")
    e.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    e.add_argument("--name", default="controller", help="symbol prefix (default controller)")
    e.add_argument("--check", type=int, default=200, metavar="N",
                   help="random observations to compare the built C with the torch policy (default 200; 0 = none)")
    e.add_argument("--report", action="store_true",
                   help="also measure flash/RAM/stack/instructions per step on an emulated Cortex-M4F (slow)")


def _add_sac(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="indoor", help="indoor (default), rescue or inspection")
    p.add_argument("--steps", type=int, default=50_000, metavar="N", help="environment steps (default 50000)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of SAC and of the training maps (default 0)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--like", type=Path, default=None, metavar="CHAMPION",
                   help="use this champion bundle's sensor layout and episode length (default: the scenario's "
                        "default layout and task time limit)")
    p.add_argument("--lr", type=float, default=3e-4, help="learning rate (default 3e-4)")
    p.add_argument("--hidden", type=_hidden, default=(256, 256, 256), metavar="W,W,W",
                   help="hidden layer widths of actor and critics (default 256,256,256)")
    p.add_argument("--batch-size", type=int, default=256, dest="batch_size", help="minibatch (default 256)")
    p.add_argument("--buffer-size", type=int, default=300_000, dest="buffer_size",
                   help="replay buffer (default 300000, capped at --steps)")
    p.add_argument("--learning-starts", type=int, default=1000, dest="learning_starts",
                   help="random-action steps before learning (default 1000)")
    p.add_argument("--reward-scale", type=float, default=0.01, dest="reward_scale",
                   help="SAC reward = env fitness reward x this (default 0.01)")
    p.add_argument("--max-time", type=float, default=None, metavar="SECONDS", dest="max_time_s",
                   help="simulated seconds per episode (default: --like's, else the scenario's task limit)")
    p.add_argument("--validation-episodes", type=int, default=5, metavar="V", dest="validation_episodes",
                   help="score the trained policy on V fixed training-side maps (default 5; 0 = skip)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from toolkit.paths import writable_dir
    from toolkit.rl import require_rl

    writable_dir(args.out, "--out")
    require_rl()
    if args.baseline == "export":
        return _export(args)
    from toolkit.rl.sac import SacOptions, train_sac

    opts = SacOptions(out=args.out, scenario=args.scenario, steps=args.steps, seed=args.seed, lr=args.lr,
                      hidden=args.hidden, batch_size=args.batch_size, buffer_size=args.buffer_size,
                      learning_starts=args.learning_starts, reward_scale=args.reward_scale,
                      max_time_s=args.max_time_s, like=args.like, validation_episodes=args.validation_episodes,
                      progress=not args.no_progress)
    train_sac(opts, log=lambda m: print(m, flush=True))
    return 0


def _export(args: argparse.Namespace) -> int:
    from toolkit.rl.export import export_sac

    res = export_sac(args.model, args.out, name=args.name, check=args.check)
    print(f"wrote {', '.join(str(p) for p in res['written'].values())}")
    chk = res["check"]
    if chk["max_abs_error_vs_torch"] is not None:
        print(f"host build vs torch policy on {chk['vectors']} observations: max abs difference "
              f"{chk['max_abs_error_vs_torch']:.3g} (float32; not bit-exact by design)")
    size = res["size"].get("host_gcc_Os")
    if size:
        print(f"{res['weights']} weights; host object (gcc -Os): {size['flash']} B text+data, {size['ram']} B bss+data")
    if args.report:
        from codegen.numerics import footprint
        from codegen.targets.errors import TargetError
        from toolkit.rl.export import sac_c_files
        from toolkit.rl.policies import load_rl_policy

        policy = load_rl_policy(args.model)
        files, weights = sac_c_files(policy, "controller")  # the emulator harness links `controller_*`
        try:
            row = footprint.measure("SAC policy", files, "cortex-m4", "float32 portable", weights, policy.num_inputs,
                                    policy.num_outputs, "float", steps=2, opt="-Os")
        except (TargetError, OSError) as exc:
            print(f"footprint not measured: {exc}")
        else:
            print(footprint.text_table([row]))
    return 0
