"""The PPO baseline's network: CNN encoders for image, map and sound, a GRU, two heads."""

from __future__ import annotations

import pickle
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

HIDDEN = 128


def _conv(in_ch: int, size: int, out: int) -> Any:
    """Three strided convolutions and a linear layer: (in_ch, size, size) -> out."""
    side = size
    for _ in range(3):
        side = (side + 2 - 3) // 2 + 1
    return nn.Sequential(
        nn.Conv2d(in_ch, 16, 3, stride=2, padding=1),
        nn.ReLU(),
        nn.Conv2d(16, 32, 3, stride=2, padding=1),
        nn.ReLU(),
        nn.Conv2d(32, 32, 3, stride=2, padding=1),
        nn.ReLU(),
        nn.Flatten(),
        nn.Linear(32 * side * side, out),
        nn.ReLU(),
    )


def obs_tensors(obs: dict[str, NDArray[Any]]) -> dict[str, Any]:
    """Batched observations (leading batch axis) as normalised float tensors."""
    rgb = torch.as_tensor(np.asarray(obs["rgb"]), dtype=torch.float32) / 255.0
    depth = torch.as_tensor(np.asarray(obs["depth"]), dtype=torch.float32) / 10.0
    image = torch.cat([rgb, depth], dim=-1).permute(0, 3, 1, 2)
    maps = torch.stack(
        [
            torch.as_tensor(np.asarray(obs["occupancy"]), dtype=torch.float32),
            torch.as_tensor(np.asarray(obs["room_heat"]), dtype=torch.float32),
        ],
        dim=1,
    )
    spec = torch.as_tensor(np.asarray(obs["spectrogram"]), dtype=torch.float32) / 5.0
    pose = torch.as_tensor(np.asarray(obs["pose"]), dtype=torch.float32)
    pose = torch.cat([pose[:, :2] / 10.0, pose[:, 2:]], dim=1)
    return {"image": image, "maps": maps, "spec": spec, "pose": pose}


class RecurrentPolicy(nn.Module):
    """Actor-critic: encoders -> GRU cell -> action logits and a value."""

    def __init__(
        self, image_size: int, map_cells: int, spec_shape: tuple[int, int, int], n_actions: int
    ) -> None:
        super().__init__()
        self.config = {
            "image_size": image_size,
            "map_cells": map_cells,
            "spec_shape": list(spec_shape),
            "n_actions": n_actions,
        }
        if spec_shape[1] != spec_shape[2]:
            raise ValueError("spectrogram must be square (bands == frames)")
        self.image = _conv(4, image_size, 128)
        self.maps = _conv(2, map_cells, 64)
        self.spec = _conv(spec_shape[0], spec_shape[1], 64)
        self.pose = nn.Sequential(nn.Linear(4, 16), nn.ReLU())
        self.gru = nn.GRUCell(128 + 64 + 64 + 16, HIDDEN)
        self.actor = nn.Linear(HIDDEN, n_actions)
        self.critic = nn.Linear(HIDDEN, 1)

    def encode(self, x: dict[str, Any]) -> Any:
        return torch.cat(
            [
                self.image(x["image"]),
                self.maps(x["maps"]),
                self.spec(x["spec"]),
                self.pose(x["pose"]),
            ],
            dim=1,
        )

    def step(self, x: dict[str, Any], h: Any, starts: Any) -> tuple[Any, Any, Any]:
        """One tick for a batch: (logits, value, new hidden); ``starts`` zeroes the memory."""
        h = h * (1.0 - starts.unsqueeze(1))
        h = self.gru(self.encode(x), h)
        return self.actor(h), self.critic(h).squeeze(1), h

    def sequence(self, x: dict[str, Any], h0: Any, starts: Any) -> tuple[Any, Any]:
        """(T, B) sequences flattened to T*B in ``x``: logits and values for every tick."""
        t_len, batch = starts.shape
        feats = self.encode(x).view(t_len, batch, -1)
        h = h0
        outs = []
        for t in range(t_len):
            h = h * (1.0 - starts[t].unsqueeze(1))
            h = self.gru(feats[t], h)
            outs.append(h)
        hs = torch.stack(outs).view(t_len * batch, -1)
        return self.actor(hs), self.critic(hs).squeeze(1)

    def initial_state(self, batch: int) -> Any:
        return torch.zeros(batch, HIDDEN)


def save_policy(policy: RecurrentPolicy, path: Any, meta: dict[str, Any]) -> None:
    torch.save({"config": policy.config, "state_dict": policy.state_dict(), "meta": meta}, path)


def load_policy(path: Any) -> tuple[RecurrentPolicy, dict[str, Any]]:
    """A saved policy; a missing or foreign file is a clear ``ValueError``."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        cfg = ckpt["config"]
        policy = RecurrentPolicy(
            int(cfg["image_size"]),
            int(cfg["map_cells"]),
            tuple(int(v) for v in cfg["spec_shape"]),  # type: ignore[arg-type]
            int(cfg["n_actions"]),
        )
        policy.load_state_dict(ckpt["state_dict"])
    except FileNotFoundError as exc:
        raise ValueError(f"{path}: no PPO checkpoint (run `home-emergency train ppo`)") from exc
    except (KeyError, RuntimeError, TypeError, ValueError, pickle.UnpicklingError) as exc:
        raise ValueError(f"{path}: not a PPO checkpoint of this project ({exc})") from exc
    policy.eval()
    return policy, dict(ckpt.get("meta", {}))
