"""The research's learned baselines: PPO (end-to-end RL) and FFO (audio -> source position).

Both train on homes generated from a seed disjoint from the benchmark's, on CPU,
with one command each (``home-emergency train ppo|ffo``); the benchmark loads the
shipped checkpoints in ``weights/`` (or those a training run wrote).
"""

from __future__ import annotations

from pathlib import Path

WEIGHTS = Path(__file__).resolve().parent / "weights"

# Benchmark homes come from seeds 0, 1, ...: training homes from far away ones.
TRAIN_HOME_SEED = 7_000_001
