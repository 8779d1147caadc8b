"""The research's learned baselines: PPO (end-to-end RL) and FFO (audio -> source position).

Both train on homes generated from a seed disjoint from the benchmark's, on CPU,
with one command each (``home-emergency train ppo|ffo``); the benchmark loads the
shipped checkpoints in ``weights/`` (or those a training run wrote).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

WEIGHTS = Path(__file__).resolve().parent / "weights"

# Benchmark homes come from seeds 0, 1, ...: training homes from far away ones.
TRAIN_HOME_SEED = 7_000_001


def write_log(rows: list[dict[str, float]], path: Path) -> Any:
    """Write a training log as CSV and return pyplot (Agg) for its curves."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
