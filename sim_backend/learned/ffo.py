"""FFO-style baseline: a network reads the sound and says where its source is.

Training (``home-emergency train ffo --out DIR``): in homes generated from a seed
the benchmark never uses, the robot is put at random free poses, the episode's
sound is rendered at its four microphones, and a small torch network learns the
source's position in the robot's frame from the per-microphone log spectrogram
and the GCC-PHAT cross-correlations of the microphone pairs. No direction is
given to it: it must hear it. The benchmark agent listens, drives to the
predicted position with OMPL, looks around there with the shared verification,
and listens again.
"""

from __future__ import annotations

import argparse
import math
import pickle
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from sim_backend.learned import write_log

MAX_LAG = 16  # samples each side: the 10 cm array spans under 5 samples at 16 kHz
POSITION_SCALE = 10.0  # metres per unit of the network's output


def gcc_phat(pcm: NDArray[np.float32], max_lag: int = MAX_LAG) -> NDArray[np.float32]:
    """(pairs, 2 * max_lag + 1) PHAT-weighted cross-correlations of every microphone pair."""
    x = np.asarray(pcm, dtype=np.float64)
    n = 1 << int(math.ceil(math.log2(max(2, x.shape[0]))))
    spec = np.fft.rfft(x, n=n, axis=0)
    rows = []
    for i in range(x.shape[1]):
        for j in range(i + 1, x.shape[1]):
            cross = spec[:, i] * np.conj(spec[:, j])
            cc = np.fft.irfft(cross / (np.abs(cross) + 1e-12), n=n)
            rows.append(np.concatenate([cc[-max_lag:], cc[: max_lag + 1]]))
    out: NDArray[np.float32] = np.asarray(rows, dtype=np.float32)
    return out


def features(pcm: NDArray[np.float32]) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    from sim_backend.gym_env import _spectrogram

    return _spectrogram(pcm, 32, 32), gcc_phat(pcm)


class LocatorNet(nn.Module):
    """Spectrogram CNN + GCC MLP -> (dx, dy) of the source in the robot frame (scaled)."""

    def __init__(self, channels: int = 4, pairs: int = 6) -> None:
        super().__init__()
        self.config = {"channels": channels, "pairs": pairs}
        self.spec = nn.Sequential(
            nn.Conv2d(channels, 16, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(16, 32, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.AdaptiveAvgPool2d(4),
            nn.Flatten(),
            nn.Linear(32 * 16, 64),
            nn.ReLU(),
        )
        self.gcc = nn.Sequential(nn.Flatten(), nn.Linear(pairs * (2 * MAX_LAG + 1), 64), nn.ReLU())
        self.head = nn.Sequential(nn.Linear(128, 64), nn.ReLU(), nn.Linear(64, 2))

    def forward(self, spec: Any, gcc: Any) -> Any:
        return self.head(torch.cat([self.spec(spec / 5.0), self.gcc(gcc)], dim=1))


@dataclass(frozen=True)
class FFOSettings:
    homes: int = 8
    episodes: int = 256
    poses_per_episode: int = 12
    epochs: int = 40
    batch: int = 64
    lr: float = 1e-3
    seed: int = 0
    threads: int = 1


def _dataset(
    episodes_path: Path, s: FFOSettings, progress: bool
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32], NDArray[np.int64]]:
    from tqdm import tqdm

    from sim_backend.episode import load_episodes
    from sim_backend.scene import load_scene
    from sim_backend.world import SimWorld

    episodes = load_episodes(episodes_path)
    rng = np.random.default_rng(s.seed)
    specs, gccs, targets, homes = [], [], [], []
    scenes: dict[str, Any] = {}
    for ep in tqdm(episodes, desc="ffo data", unit="ep", disable=not progress):
        if ep.scene not in scenes:
            scenes[ep.scene] = load_scene(episodes_path.parent / ep.scene)
        scene = scenes[ep.scene]
        world = SimWorld(scene, ep)
        free = np.argwhere(world.grid.free_for(world.settings.robot_radius))
        sx, sy = ep.source.position
        for _ in range(s.poses_per_episode):
            cell = free[int(rng.integers(len(free)))]
            x, y = world.grid.to_world((int(cell[0]), int(cell[1])))
            yaw = float(rng.uniform(-math.pi, math.pi))
            w = SimWorld(scene, replace(ep, start=(x, y, yaw)), grid=world.grid)
            pcm, _ = w.listen()
            spec, gcc = features(pcm)
            dx, dy = sx - x, sy - y
            c, sn = math.cos(yaw), math.sin(yaw)
            specs.append(spec)
            gccs.append(gcc)
            targets.append(
                [(c * dx + sn * dy) / POSITION_SCALE, (-sn * dx + c * dy) / POSITION_SCALE]
            )
            homes.append(sorted(scenes).index(ep.scene))
    return (
        np.stack(specs).astype(np.float32),
        np.stack(gccs).astype(np.float32),
        np.asarray(targets, dtype=np.float32),
        np.asarray(homes, dtype=np.int64),
    )


def train(out: Path, s: FFOSettings, progress: bool = True) -> Path:
    """Build the dataset, train, write ``out/ffo.pt``, a CSV log and a learning curve."""
    from tqdm import tqdm

    from sim_backend.learned.ppo import training_episodes

    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(s.seed)
    torch.set_num_threads(s.threads)
    t0 = time.perf_counter()
    episodes = training_episodes(out, s.homes, s.episodes, s.seed)
    spec, gcc, y, home = _dataset(episodes, s, progress)
    # Validation: whole homes held out, never poses of a home seen in training.
    val = home == home.max()
    tr = ~val
    net = LocatorNet(spec.shape[1], gcc.shape[1])
    opt = torch.optim.Adam(net.parameters(), lr=s.lr)
    t_spec, t_gcc, t_y = (torch.as_tensor(a) for a in (spec, gcc, y))
    tr_idx = torch.as_tensor(np.flatnonzero(tr))
    va_idx = torch.as_tensor(np.flatnonzero(val))
    rows = []
    for epoch in tqdm(range(1, s.epochs + 1), desc="train ffo", unit="epoch", disable=not progress):
        net.train()
        perm = tr_idx[torch.randperm(len(tr_idx))]
        total = 0.0
        for k in range(0, len(perm), s.batch):
            b = perm[k : k + s.batch]
            loss: Any = nn.functional.smooth_l1_loss(net(t_spec[b], t_gcc[b]), t_y[b])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(b)
        net.eval()
        with torch.no_grad():
            err = (net(t_spec[va_idx], t_gcc[va_idx]) - t_y[va_idx]).norm(dim=1) * POSITION_SCALE
            base = t_y[va_idx].norm(dim=1) * POSITION_SCALE
        rows.append(
            {
                "epoch": epoch,
                "train_loss": total / max(1, len(perm)),
                "val_median_error_m": float(err.median()),
                "val_median_distance_m": float(base.median()),
            }
        )
    meta = {"settings": asdict(s), "samples": int(len(y)), "wall_s": time.perf_counter() - t0}
    meta.update(rows[-1])
    torch.save({"config": net.config, "state_dict": net.state_dict(), "meta": meta}, out / "ffo.pt")
    _write_log(rows, out)
    return out / "ffo.pt"


def _write_log(rows: list[dict[str, float]], out: Path) -> None:
    plt = write_log(rows, out / "ffo_log.csv")

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    ep = [r["epoch"] for r in rows]
    axes[0].plot(ep, [r["train_loss"] for r in rows])
    axes[0].set_title("training loss (smooth L1)", fontsize=9)
    axes[1].plot(ep, [r["val_median_error_m"] for r in rows], label="median error")
    axes[1].plot(ep, [r["val_median_distance_m"] for r in rows], "--", label="predict 'here'")
    axes[1].set_title("held-out home: source position error (m)", fontsize=9)
    axes[1].legend(fontsize=8)
    for ax in axes:
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
    fig.suptitle("FFO training")
    fig.tight_layout()
    fig.savefig(out / "ffo_curves.png", dpi=110)
    plt.close(fig)


def load_locator(path: Path) -> tuple[LocatorNet, dict[str, Any]]:
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        net = LocatorNet(int(ckpt["config"]["channels"]), int(ckpt["config"]["pairs"]))
        net.load_state_dict(ckpt["state_dict"])
    except FileNotFoundError as exc:
        raise ValueError(f"{path}: no FFO checkpoint (run `home-emergency train ffo`)") from exc
    except (KeyError, RuntimeError, TypeError, ValueError, pickle.UnpicklingError) as exc:
        raise ValueError(f"{path}: not an FFO checkpoint of this project ({exc})") from exc
    net.eval()
    return net, dict(ckpt.get("meta", {}))


def predict(
    net: LocatorNet, pcm: NDArray[np.float32], pose: tuple[float, float, float]
) -> tuple[float, float]:
    """The predicted source position in the map frame, heard from ``pose``."""
    spec, gcc = features(pcm)
    with torch.no_grad():
        dx, dy = (
            net(torch.as_tensor(spec[None]), torch.as_tensor(gcc[None]))[0].numpy() * POSITION_SCALE
        )
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    return (x + c * float(dx) - s * float(dy), y + s * float(dx) + c * float(dy))


def main(args: argparse.Namespace) -> int:
    s = FFOSettings(
        homes=args.homes, epochs=args.epochs, poses_per_episode=args.poses, seed=args.seed
    )
    path = train(args.out, s, progress=not args.no_progress)
    print(f"wrote {path}, {args.out / 'ffo_log.csv'} and {args.out / 'ffo_curves.png'}")
    return 0
