"""``home-emergency train audio|ppo|ffo``: argument parsing without importing torch."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_train_arguments(tr: argparse.ArgumentParser) -> None:
    tr.add_argument(
        "what",
        choices=["audio", "ppo", "ffo"],
        help="audio: the sound-event model; ppo, ffo: the learned benchmark baselines",
    )
    tr.add_argument("rest", nargs=argparse.REMAINDER, help="its options (see `train WHAT --help`)")


def _ppo_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="home-emergency train ppo",
        description="Train the PPO baseline (CNN + GRU policy) on generated training homes.",
    )
    p.add_argument("--out", type=Path, required=True, help="folder for checkpoints, log, curves")
    p.add_argument("--steps", type=int, default=40_000, help="environment steps (default 40000)")
    p.add_argument("--envs", type=int, default=4, help="parallel environments (default 4)")
    p.add_argument("--homes", type=int, default=8, help="training homes to generate (default 8)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-progress", action="store_true")
    return p


def _ffo_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="home-emergency train ffo",
        description="Train the FFO baseline: a network from rendered audio to the source position.",
    )
    p.add_argument("--out", type=Path, required=True, help="folder for checkpoint, log, curves")
    p.add_argument("--homes", type=int, default=8, help="training homes to generate (default 8)")
    p.add_argument("--epochs", type=int, default=40)
    p.add_argument("--poses", type=int, default=12, help="robot poses per episode (default 12)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-progress", action="store_true")
    return p


def run_train(args: argparse.Namespace) -> int:
    if args.what == "audio":
        from sim_backend.bench import train_audio

        return int(train_audio.main(args.rest))
    parser = _ppo_parser() if args.what == "ppo" else _ffo_parser()
    opts = parser.parse_args(args.rest)
    try:
        if args.what == "ppo":
            from sim_backend.learned import ppo

            return ppo.main(opts)
        from sim_backend.learned import ffo

        return ffo.main(opts)
    except ImportError as exc:
        print(
            f"home-emergency: error: {exc.name or exc}: the learned baselines need torch and "
            "gymnasium (pip install 'home-emergency[torch,learned]')"
        )
        return 2
