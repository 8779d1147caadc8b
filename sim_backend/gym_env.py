"""A Gymnasium environment over the simulator: the research's AudioGoal task.

    import gymnasium
    import sim_backend.gym_env  # registers the id

    env = gymnasium.make("HomeEmergency-v0", episodes="out/bench/benchmark_episodes.jsonl")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(2)  # forward

Actions are the research's discrete moves: 0 turn left 15°, 1 turn right 15°,
2 forward 0.15 m, 3 collect audio. Every action spends one step of the
episode's budget; a refused move (into a wall or furniture) spends it too.

Observations (a ``Dict`` of fixed shapes, whatever the home):

- ``rgb`` / ``depth``: the egocentric RGB-D frame, downsampled;
- ``spectrogram``: log power of the last collected audio window, per microphone,
  pooled to a fixed number of bands and frames (the sound is heard at reset);
- ``pose``: x, y (m, map frame), sin and cos of the heading;
- ``occupancy``, ``room_heat``: egocentric crops of the occupancy map and of the
  room map coloured by the (noisy) activity heatmap the episode gives, centred on
  the robot and rotated to its heading (forward is up).

The reward is the research's: +1 for a step that brings the robot closer to the
source (geodesic), -1 for one that takes it farther, +10 when it reaches a good
view of the source (the benchmark's success test), -0.01 per step. An episode
terminates at that view and is truncated when the step budget runs out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from sim_backend.camera import CameraModel, render
from sim_backend.episode import Episode, load_episodes
from sim_backend.scene import Scene, load_scene
from sim_backend.world import SimSettings, SimWorld

ENV_ID = "HomeEmergency-v0"
ACTIONS = ("turn_left", "turn_right", "forward", "listen")
CHANNELS = 4  # the simulated robot's microphones

# Reward terms of the research's PPO baseline.
REWARD_CLOSER = 1.0
REWARD_FARTHER = -1.0
REWARD_FOUND = 10.0
REWARD_STEP = -0.01

# A step changes the geodesic distance by at most one forward move; below this it
# counts as neither closer nor farther (turns, refused moves).
_MOVE_EPS = 0.02


def good_view(world: SimWorld, min_fraction: float, max_distance: float) -> bool:
    """Whether the source fills ``min_fraction`` of the frame within ``max_distance``, in sight."""
    view = world.view_of(world.source_item)
    return (
        view is not None
        and view.visible
        and view.fraction >= min_fraction
        and view.distance <= max_distance
    )


def _spectrogram(pcm: NDArray[np.float32], bands: int, frames: int) -> NDArray[np.float32]:
    """(channels, bands, frames) log power, pooled from a 512-point STFT."""
    n_fft, hop = 512, 256
    x = np.asarray(pcm, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    need = n_fft + hop * (frames - 1)
    if x.shape[0] < need:
        x = np.pad(x, ((need - x.shape[0], 0), (0, 0)))
    out = np.empty((x.shape[1], bands, frames), dtype=np.float32)
    window = np.hanning(n_fft)
    # Log-spaced band edges over the FFT bins: more resolution where speech and alarms are.
    edges = np.unique(np.geomspace(2, n_fft // 2 + 1, bands + 1).astype(int))
    edges = np.pad(edges, (0, max(0, bands + 1 - edges.size)), mode="edge")
    for c in range(x.shape[1]):
        sig = x[:, c]
        starts = np.linspace(0, sig.size - n_fft, frames).astype(int)
        seg = np.stack([sig[s : s + n_fft] for s in starts]) * window
        power = np.abs(np.fft.rfft(seg, axis=1)) ** 2
        cums = np.concatenate([np.zeros((frames, 1)), np.cumsum(power, axis=1)], axis=1)
        width = np.maximum(edges[1:] - edges[:-1], 1)
        band = (cums[:, edges[1:]] - cums[:, edges[:-1]]) / width
        out[c] = np.log10(1e-10 + band.T).astype(np.float32)
    return np.clip(out, -10.0, 10.0)


class Observer:
    """Builds the environment's observations from a running world (also used by the agents)."""

    def __init__(
        self,
        world: SimWorld,
        image_size: int = 64,
        map_cells: int = 64,
        map_resolution: float = 0.1,
        bands: int = 32,
        frames: int = 32,
    ) -> None:
        self.world = world
        self._cells, self._map_res = map_cells, map_resolution
        self._bands, self._frames = bands, frames
        self._camera = CameraModel(width=image_size, height=image_size, hfov_deg=90.0)
        self._heat_grid = self._heat(world, world.episode)
        self._spec = np.zeros((CHANNELS, bands, frames), np.float32)

    def hear(self) -> None:
        """Take in the window the robot just collected."""
        pcm, _ = self.world.listen()
        self._spec = _spectrogram(pcm, self._bands, self._frames)

    @staticmethod
    def _heat(w: SimWorld, episode: Episode) -> NDArray[np.float32]:
        lut = np.zeros(len(w.grid.room_ids) + 1, dtype=np.float32)
        for i, room in enumerate(w.grid.room_ids):
            lut[i] = float(np.clip(episode.heatmap.get(room, 0.0), 0.0, 1.0))
        idx = np.where(w.grid.room_index >= 0, w.grid.room_index, len(w.grid.room_ids))
        heat: NDArray[np.float32] = lut[idx]
        return heat

    def _crop(self, values: NDArray[Any], fill: float) -> NDArray[Any]:
        """An egocentric crop of a map layer: robot at the centre, its heading up."""
        w = self.world
        n, res = self._cells, self._map_res
        k = (np.arange(n) - (n - 1) / 2.0) * res
        fwd, side = np.meshgrid(k[::-1], k, indexing="ij")  # row 0 is farthest ahead
        c, s = math.cos(w.yaw), math.sin(w.yaw)
        xs = w.x + fwd * c + side * s
        ys = w.y + fwd * s - side * c
        g = w.grid
        cols = np.floor((xs - g.origin[0]) / g.resolution).astype(int)
        rows = np.floor((ys - g.origin[1]) / g.resolution).astype(int)
        inside = (rows >= 0) & (rows < g.shape[0]) & (cols >= 0) & (cols < g.shape[1])
        out = np.full((n, n), fill, dtype=values.dtype)
        out[inside] = values[rows[inside], cols[inside]]
        return out

    def observe(self) -> dict[str, NDArray[Any]]:
        w = self.world
        frame = render(w.scene, w.grid, (w.x, w.y, w.yaw), [w.source_item], self._camera)
        depth = np.clip(np.nan_to_num(frame.depth, nan=10.0, posinf=10.0), 0.0, 10.0)
        return {
            "rgb": np.ascontiguousarray(frame.rgb, dtype=np.uint8),
            "depth": np.asarray(depth, dtype=np.float32)[:, :, None],
            "spectrogram": self._spec.copy(),
            "pose": np.array([w.x, w.y, math.sin(w.yaw), math.cos(w.yaw)], dtype=np.float32),
            "occupancy": self._crop(w.grid.occupied.astype(np.uint8), 1),
            "room_heat": self._crop(self._heat_grid, 0.0).astype(np.float32),
        }


class HomeEmergencyEnv(gymnasium.Env[dict[str, NDArray[Any]], np.int64]):
    """The AudioGoal task over episode files (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        episodes: str | Path | Sequence[Episode],
        scene_dir: str | Path | None = None,
        *,
        image_size: int = 64,
        map_cells: int = 64,
        map_resolution: float = 0.1,
        spectrogram_bands: int = 32,
        spectrogram_frames: int = 32,
        found_fraction: float | None = None,
        found_distance: float | None = None,
        step_budget: int | None = None,
        render_mode: str | None = None,
        settings: SimSettings | None = None,
    ) -> None:
        if isinstance(episodes, (str, Path)):
            path = Path(episodes)
            self._episodes = load_episodes(path)
            self._scene_dir = Path(scene_dir) if scene_dir is not None else path.parent
        else:
            self._episodes = list(episodes)
            self._scene_dir = Path(scene_dir) if scene_dir is not None else Path(".")
        if not self._episodes:
            raise ValueError("HomeEmergencyEnv: no episodes given")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: expected None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self._settings = settings or SimSettings()
        self._image = image_size
        self._cells = map_cells
        self._map_res = map_resolution
        self._bands, self._frames = spectrogram_bands, spectrogram_frames
        # The benchmark's success test unless told otherwise.
        self._found_fraction = (
            found_fraction if found_fraction is not None else self._settings.success_min_fraction
        )
        self._found_distance = (
            found_distance if found_distance is not None else self._settings.success_max_distance
        )
        self._budget = step_budget
        self._image_size = image_size
        self._scenes: dict[str, Scene] = {}
        channels = CHANNELS
        self.action_space: spaces.Discrete = spaces.Discrete(len(ACTIONS))
        self.observation_space = spaces.Dict(  # type: ignore[assignment]
            {
                "rgb": spaces.Box(0, 255, (image_size, image_size, 3), np.uint8),
                "depth": spaces.Box(0.0, 10.0, (image_size, image_size, 1), np.float32),
                "spectrogram": spaces.Box(
                    -10.0, 10.0, (channels, spectrogram_bands, spectrogram_frames), np.float32
                ),
                "pose": spaces.Box(-1e4, 1e4, (4,), np.float32),
                "occupancy": spaces.Box(0, 1, (map_cells, map_cells), np.uint8),
                "room_heat": spaces.Box(0.0, 1.0, (map_cells, map_cells), np.float32),
            }
        )
        self.world: SimWorld | None = None
        self._observer: Observer | None = None
        self._dist: NDArray[np.float64] | None = None
        self._last_d = math.inf

    # --- the Gymnasium contract --------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
        super().reset(seed=seed)
        episode = self._pick(options)
        if self._budget is not None:
            from dataclasses import replace

            episode = replace(episode, step_budget=self._budget)
        scene = self._scene(episode.scene)
        w = SimWorld(scene, episode, self._settings)
        self.world = w
        src = episode.source.position
        self._dist, _ = w.grid.distance_field(src[0], src[1], w.settings.robot_radius)
        self._observer = Observer(
            w, self._image_size, self._cells, self._map_res, self._bands, self._frames
        )
        # The sound has just happened: the first observation carries it.
        self._observer.hear()
        self._last_d = self._geodesic()
        return self._observer.observe(), self._info(found=False)

    def step(
        self, action: np.int64 | int
    ) -> tuple[dict[str, NDArray[Any]], SupportsFloat, bool, bool, dict[str, Any]]:
        w, observer = self.world, self._observer
        if w is None or observer is None:
            raise RuntimeError("step() before reset()")
        a = int(action)
        if not 0 <= a < len(ACTIONS):
            raise ValueError(f"action: expected 0..{len(ACTIONS) - 1}, got {action!r}")
        reply = w.step(ACTIONS[a])
        reward = REWARD_STEP
        if ACTIONS[a] == "listen":
            observer.hear()
        d = self._geodesic()
        if math.isfinite(d) and math.isfinite(self._last_d):
            if d < self._last_d - _MOVE_EPS:
                reward += REWARD_CLOSER
            elif d > self._last_d + _MOVE_EPS:
                reward += REWARD_FARTHER
        self._last_d = d
        found = good_view(w, self._found_fraction, self._found_distance)
        if found:
            reward += REWARD_FOUND
        truncated = not found and w.budget_left <= 0
        info = self._info(found=found)
        info["collided"] = bool(reply.collided)
        return observer.observe(), reward, found, truncated, info

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode != "rgb_array" or self.world is None:
            return None
        w = self.world
        frame = render(w.scene, w.grid, (w.x, w.y, w.yaw), [w.source_item], w.camera)
        return frame.rgb

    # --- pieces ---------------------------------------------------------------------------

    def _pick(self, options: dict[str, Any] | None) -> Episode:
        if options and "episode_id" in options:
            wanted = str(options["episode_id"])
            for e in self._episodes:
                if e.id == wanted:
                    return e
            raise ValueError(f"options.episode_id: no episode {wanted!r}")
        if options and "index" in options:
            return self._episodes[int(options["index"]) % len(self._episodes)]
        return self._episodes[int(self.np_random.integers(len(self._episodes)))]

    def _scene(self, name: str) -> Scene:
        if name not in self._scenes:
            p = Path(name)
            self._scenes[name] = load_scene(p if p.is_absolute() else self._scene_dir / p)
        return self._scenes[name]

    def _geodesic(self) -> float:
        w, dist = self.world, self._dist
        assert w is not None and dist is not None
        r, c = w.grid.to_cell(w.x, w.y)
        if not w.grid.in_bounds((r, c)):
            return math.inf
        return float(dist[r, c])

    def _info(self, found: bool) -> dict[str, Any]:
        w = self.world
        assert w is not None
        return {
            "episode_id": w.episode.id,
            "steps": w.steps,
            "found": found,
            "geodesic_m": self._last_d,
            "collisions": w.collisions,
        }


def register() -> None:
    """Register :data:`ENV_ID` with Gymnasium (idempotent)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="sim_backend.gym_env:HomeEmergencyEnv")


register()
