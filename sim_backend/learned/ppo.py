"""Recurrent PPO (clipped surrogate, GAE) for the AudioGoal environment, on CPU.

``home-emergency train ppo --out DIR`` generates training homes (a seed disjoint
from the benchmark's), trains the CNN + GRU policy for ``--steps`` environment
steps with a progress bar, writes checkpoints, a CSV log and learning curves.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sim_backend.learned import TRAIN_HOME_SEED, write_log


@dataclass(frozen=True)
class PPOSettings:
    steps: int = 40_000  # environment steps in all
    envs: int = 4
    rollout: int = 128  # steps per env between updates
    epochs: int = 4
    minibatches: int = 2  # over envs (sequences stay whole for the GRU)
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    lr: float = 3e-4
    entropy: float = 0.01
    value_coef: float = 0.5
    max_grad_norm: float = 0.5
    homes: int = 8
    episodes: int = 256
    step_budget: int = 250  # per training episode (the benchmark's is 500)
    seed: int = 0
    threads: int = 1

    def __post_init__(self) -> None:
        if self.envs % self.minibatches:
            raise ValueError("envs must be a multiple of minibatches")
        for name in ("steps", "envs", "rollout", "epochs", "homes", "episodes", "step_budget"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: expected >= 1, got {getattr(self, name)}")


def training_episodes(out: Path, homes: int, count: int, seed: int) -> Path:
    """Homes and episodes for training, from seeds the benchmark never uses."""
    from sim_backend.episode import save_episodes
    from sim_backend.episodegen import generate_episodes
    from sim_backend.homegen import generate_homes
    from sim_backend.scene import load_scene

    target = out / "train_episodes.jsonl"
    if target.exists():
        return target
    paths = generate_homes(homes, TRAIN_HOME_SEED + seed, out / "homes")
    scenes = [(p.relative_to(out).as_posix(), load_scene(p)) for p in paths]
    save_episodes(generate_episodes(scenes, count, TRAIN_HOME_SEED + seed), target)
    return target


def _stack(obs: dict[str, Any]) -> dict[str, Any]:
    from sim_backend.learned.policy import obs_tensors

    return obs_tensors(obs)


def _cat(parts: list[dict[str, Any]]) -> dict[str, Any]:
    return {k: torch.cat([p[k] for p in parts]) for k in parts[0]}


def train(out: Path, s: PPOSettings, progress: bool = True) -> Path:
    """Train and return the path of the final checkpoint (``out/ppo.pt``)."""
    import gymnasium
    from tqdm import tqdm

    from sim_backend.gym_env import HomeEmergencyEnv
    from sim_backend.learned.policy import RecurrentPolicy, save_policy

    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(s.seed)
    torch.set_num_threads(s.threads)
    episodes = training_episodes(out, s.homes, s.episodes, s.seed)

    def make(i: int) -> Any:
        return lambda: HomeEmergencyEnv(episodes, step_budget=s.step_budget)

    envs = gymnasium.vector.SyncVectorEnv(
        [make(i) for i in range(s.envs)],
        autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP,
    )
    obs, _ = envs.reset(seed=s.seed)
    space: Any = envs.single_observation_space
    policy = RecurrentPolicy(
        space["rgb"].shape[0],
        space["occupancy"].shape[0],
        tuple(space["spectrogram"].shape),
        int(getattr(envs.single_action_space, "n", 4)),
    )
    opt = torch.optim.Adam(policy.parameters(), lr=s.lr, eps=1e-5)
    h = policy.initial_state(s.envs)
    starts = torch.ones(s.envs)
    updates = max(1, math.ceil(s.steps / (s.envs * s.rollout)))
    log_rows: list[dict[str, float]] = []
    ep_return = np.zeros(s.envs)
    done_returns: list[float] = []
    done_found: list[float] = []
    steps_done = 0
    t0 = time.perf_counter()
    bar = tqdm(
        total=updates * s.envs * s.rollout, desc="train ppo", unit="step", disable=not progress
    )
    for update in range(1, updates + 1):
        frac = 1.0 - (update - 1) / updates
        for g in opt.param_groups:
            g["lr"] = s.lr * frac
        h0 = h.clone()
        b_obs: list[dict[str, Any]] = []
        b_starts, b_act, b_logp, b_val, b_rew, b_done = [], [], [], [], [], []
        for _ in range(s.rollout):
            x = _stack(obs)
            with torch.no_grad():
                logits, value, h = policy.step(x, h, starts)
            dist: Any = torch.distributions.Categorical(logits=logits)
            action = dist.sample()
            obs, reward, term, trunc, info = envs.step(action.numpy())
            done = np.logical_or(term, trunc)
            b_obs.append(x)
            b_starts.append(starts)
            b_act.append(action)
            b_logp.append(dist.log_prob(action))
            b_val.append(value)
            b_rew.append(torch.as_tensor(reward, dtype=torch.float32))
            b_done.append(torch.as_tensor(done, dtype=torch.float32))
            ep_return += reward
            for i in np.flatnonzero(done):
                done_returns.append(float(ep_return[i]))
                done_found.append(float(bool(term[i])))
                ep_return[i] = 0.0
            starts = torch.as_tensor(done, dtype=torch.float32)
            steps_done += s.envs
            bar.update(s.envs)
        with torch.no_grad():
            _, last_value, _ = policy.step(_stack(obs), h, starts)
        rewards, dones, values = torch.stack(b_rew), torch.stack(b_done), torch.stack(b_val)
        adv = torch.zeros_like(rewards)
        gae = torch.zeros(s.envs)
        for t in reversed(range(s.rollout)):
            nxt = last_value if t == s.rollout - 1 else values[t + 1]
            nonterminal = 1.0 - dones[t]
            delta = rewards[t] + s.gamma * nxt * nonterminal - values[t]
            gae = delta + s.gamma * s.gae_lambda * nonterminal * gae
            adv[t] = gae
        returns = adv + values
        acts, logps = torch.stack(b_act), torch.stack(b_logp)
        seq_starts = torch.stack(b_starts)
        per_mb = s.envs // s.minibatches
        stats = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0}
        for _ in range(s.epochs):
            order = torch.randperm(s.envs)
            for m in range(s.minibatches):
                idx = order[m * per_mb : (m + 1) * per_mb]
                x = _cat([{k: v[idx] for k, v in o.items()} for o in b_obs])
                logits, value = policy.sequence(x, h0[idx], seq_starts[:, idx])
                dist = torch.distributions.Categorical(logits=logits)
                a = acts[:, idx].reshape(-1)
                new_logp = dist.log_prob(a)
                mb_adv = adv[:, idx].reshape(-1)
                mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
                ratio = torch.exp(new_logp - logps[:, idx].reshape(-1))
                pg = -torch.min(ratio * mb_adv, ratio.clamp(1 - s.clip, 1 + s.clip) * mb_adv).mean()
                vloss = 0.5 * ((value - returns[:, idx].reshape(-1)) ** 2).mean()
                ent = dist.entropy().mean()
                loss = pg + s.value_coef * vloss - s.entropy * ent
                opt.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(policy.parameters(), s.max_grad_norm)
                opt.step()
                stats = {
                    "policy_loss": float(pg.detach()),
                    "value_loss": float(vloss.detach()),
                    "entropy": float(ent.detach()),
                }
        recent_r = done_returns[-20:]
        recent_f = done_found[-20:]
        row = {
            "update": float(update),
            "steps": float(steps_done),
            "episodes": float(len(done_returns)),
            "mean_return": float(np.mean(recent_r)) if recent_r else float("nan"),
            "found_rate": float(np.mean(recent_f)) if recent_f else float("nan"),
            "wall_s": time.perf_counter() - t0,
            **stats,
        }
        log_rows.append(row)
        bar.set_postfix(ret=f"{row['mean_return']:.2f}", found=f"{row['found_rate']:.2f}")
        if update % 10 == 0 or update == updates:
            meta = {"settings": asdict(s), "steps": steps_done, "wall_s": row["wall_s"]}
            save_policy(policy, out / "ppo.pt", meta)
    bar.close()
    envs.close()
    _write_log(log_rows, out)
    return out / "ppo.pt"


def _write_log(rows: list[dict[str, float]], out: Path) -> None:
    plt = write_log(rows, out / "ppo_log.csv")

    steps = [r["steps"] for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    for ax, key, title in (
        (axes[0], "mean_return", "episode return (last 20 episodes)"),
        (axes[1], "found_rate", "episodes ending at a good view (last 20)"),
        (axes[2], "entropy", "policy entropy"),
    ):
        ax.plot(steps, [r[key] for r in rows])
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
    fig.suptitle("PPO training (CNN + GRU, research reward)")
    fig.tight_layout()
    fig.savefig(out / "ppo_curves.png", dpi=110)
    plt.close(fig)


def main(args: argparse.Namespace) -> int:
    try:
        s = PPOSettings(
            steps=args.steps,
            envs=args.envs,
            minibatches=2 if args.envs % 2 == 0 else 1,
            homes=args.homes,
            seed=args.seed,
        )
    except ValueError as exc:
        print(f"error: {exc}")
        return 2
    path = train(args.out, s, progress=not args.no_progress)
    print(f"wrote {path}, {args.out / 'ppo_log.csv'} and {args.out / 'ppo_curves.png'}")
    return 0
