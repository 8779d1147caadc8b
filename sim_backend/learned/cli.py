"""``home-emergency train ppo|ffo``: argument parsing without importing torch."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_train_parsers(train_sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    ppo = train_sub.add_parser("ppo", help="PPO baseline (CNN + GRU policy) on training homes")
    ppo.add_argument("--out", type=Path, required=True, help="folder for checkpoints, log, curves")
    ppo.add_argument("--steps", type=int, default=40_000, help="environment steps (default 40000)")
    ppo.add_argument("--envs", type=int, default=4, help="parallel environments (default 4)")
    ppo.add_argument("--homes", type=int, default=8, help="training homes to generate (default 8)")
    ppo.add_argument("--seed", type=int, default=0)
    ppo.add_argument("--no-progress", action="store_true")
    ppo.set_defaults(train_what="ppo")

    ffo = train_sub.add_parser("ffo", help="FFO baseline: audio -> source position network")
    ffo.add_argument(
        "--out", type=Path, required=True, help="folder for the checkpoint, log, curves"
    )
    ffo.add_argument("--homes", type=int, default=8, help="training homes to generate (default 8)")
    ffo.add_argument("--epochs", type=int, default=40)
    ffo.add_argument("--poses", type=int, default=12, help="robot poses per episode (default 12)")
    ffo.add_argument("--seed", type=int, default=0)
    ffo.add_argument("--no-progress", action="store_true")
    ffo.set_defaults(train_what="ffo")


def run_train(args: argparse.Namespace) -> int:
    try:
        if args.train_what == "ppo":
            from sim_backend.learned import ppo

            return ppo.main(args)
        from sim_backend.learned import ffo

        return ffo.main(args)
    except ImportError as exc:
        print(
            f"home-emergency: error: {exc.name or exc}: the learned baselines need torch and "
            "gymnasium (pip install 'home-emergency[torch,learned]')"
        )
        return 2
