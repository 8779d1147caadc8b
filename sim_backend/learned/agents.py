"""The learned baselines as benchmark agents, on the shared body and verification.

Both act only through the body every baseline uses: its moves spend steps (a
refused move too), and its verification and confirmation are the shared ones,
so a learned agent differs from the others only in where it decides to go.
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from sim_backend.learned import WEIGHTS
from sim_backend.world import SimWorld


class Body(Protocol):
    """What an agent may do (``sim_backend.agents._Body``)."""

    s: Any

    def act(self, action: str) -> None: ...
    def tick(self) -> None: ...
    def maybe_verify(self) -> None: ...
    def scan(self) -> None: ...
    def face(self, yaw: float) -> None: ...
    def forward(self) -> bool: ...


def weights_path(name: str, folder: Path | None = None) -> Path:
    """``ppo.pt`` / ``ffo.pt`` in ``folder`` or the shipped weights."""
    return (folder or WEIGHTS) / f"{name}.pt"


@lru_cache(maxsize=4)
def _policy(path: str) -> Any:
    from sim_backend.learned.policy import load_policy

    return load_policy(Path(path))[0]


@lru_cache(maxsize=4)
def _locator(path: str) -> Any:
    from sim_backend.learned.ffo import load_locator

    return load_locator(Path(path))[0]


def run_ppo(body: Body, world: SimWorld, rng: np.random.Generator, weights: Path) -> None:
    """Act as the trained policy samples, verifying as every baseline does."""
    import torch

    from sim_backend.gym_env import ACTIONS, Observer
    from sim_backend.learned.policy import obs_tensors

    torch.set_num_threads(1)
    policy = _policy(str(weights))
    cfg = policy.config
    observer = Observer(
        world,
        image_size=int(cfg["image_size"]),
        map_cells=int(cfg["map_cells"]),
        bands=int(cfg["spec_shape"][1]),
        frames=int(cfg["spec_shape"][2]),
    )
    observer.hear()  # the sound that started the episode
    h = policy.initial_state(1)
    start = torch.ones(1)
    gen = torch.Generator().manual_seed(int(rng.integers(2**31)))
    while True:
        body.tick()
        obs = observer.observe()
        with torch.no_grad():
            x = obs_tensors({k: v[None] for k, v in obs.items()})
            logits, _, h = policy.step(x, h, start)
            probs = torch.softmax(logits[0], dim=0)
            a = int(torch.multinomial(probs, 1, generator=gen))
        start = torch.zeros(1)
        body.act(ACTIONS[a])
        if ACTIONS[a] == "listen":
            observer.hear()
        body.maybe_verify()


def run_ffo(body: Body, world: SimWorld, weights: Path, rounds: int = 4) -> None:
    """Listen, go where the network says the sound came from, look around; repeat."""
    from sim_backend.learned.ffo import predict
    from skills.planning import OmplPlanner, PlanningError

    net = _locator(str(weights))
    r = world.settings.robot_radius
    planner = OmplPlanner(world.grid, r)  # bounded by iterations: the same plan under any load
    for k in range(rounds):
        body.tick()
        body.act("listen")
        pcm, _ = world.listen()
        gx, gy = predict(net, pcm, (world.x, world.y, world.yaw))
        try:
            plan = planner.plan((world.x, world.y), (gx, gy), seed=world.episode.seed + k)
        except PlanningError:
            body.scan()
            continue
        for wx, wy in plan.waypoints[1:]:
            while math.hypot(wx - world.x, wy - world.y) > world.settings.forward_m / 2:
                body.tick()
                body.face(math.atan2(wy - world.y, wx - world.x))
                body.maybe_verify()
                if not body.forward():
                    break
                body.maybe_verify()
        body.scan()
