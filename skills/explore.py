"""The explore skill: drive through the home once and build the P-DSG from what the camera saw.

The research explores every home before any episode (paper §IV-A). The robot is
given the 2-D occupancy and room maps; it visits each room's viewpoint (from the
places graph) with the navigate skill's planner and follower, looks 360° there,
and looks again after every driving leg on the way. Every look is a *semantic
frame*: per pixel an object id and a depth. Each pixel of an object becomes a
3-D point (camera intrinsics, pitch and pose), the points of one object id are
fused over all sightings, and the object enters the graph with the category the
frames voted for, a position and footprint from the spread of its points, and
the room the room map puts that position in.

Objects come ONLY from what the camera saw; a scene file's object list is never
read here. In the simulator the semantic frame is privileged ground truth
(``sim/privileged/semantic``); on a real robot an object detector on the RGB-D
camera would produce the same (id, category, pixels) observations.
"""

from __future__ import annotations

import base64
import logging
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from interfaces.action import GoalContext, SkillFailure, refused
from interfaces.backend import Backend
from interfaces.messages import (
    ErrorCode,
    ExploreFeedback,
    ExploreGoal,
    ExploreResult,
    Message,
    NavigateGoal,
    NavigateResult,
    Pose,
    SemanticFrame,
)
from interfaces.validation import Document, StrictFloat, StrictInt, StrictStr
from skills.navigate import NavigateSkill
from world_model.maps import GridMap, grid_from_info
from world_model.pdsg import ObjectNode, SceneGraph
from world_model.places import PlacesGraph
from world_model.traits import (
    DEFAULT_TABLE,
    LlmTraitProvider,
    LlmTraitSettings,
    TableTraitProvider,
    TraitProvider,
)

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]


class ExploreSettings(Document):
    """Knobs of exploration (config section ``explore``)."""

    leg_steps: StrictInt = Field(default=8, ge=1, le=1000)
    """Navigate actions between looks while driving to a room."""
    scan_deg: StrictFloat = Field(default=360.0, ge=0, le=720)
    """The look-around at each room's viewpoint."""
    look_every_turns: StrictInt = Field(default=1, ge=1, le=24)
    """Semantic frames per scan: one every this many turns."""
    max_steps_per_room: StrictInt = Field(default=600, ge=10, le=100_000)
    """Give a room up after this many driving steps."""
    min_pixels: StrictInt = Field(default=6, ge=1, le=10_000)
    """An object must cover this many pixels of a frame to count as seen."""
    max_range_m: StrictFloat = Field(default=6.0, ge=0.5, le=50, json_schema_extra={"unit": "m"})
    """Points farther than this are not trusted."""
    cell_m: StrictFloat = Field(default=0.05, ge=0.01, le=0.5, json_schema_extra={"unit": "m"})
    """Observed points are fused on a grid of this pitch."""
    extent_percentile: StrictFloat = Field(default=2.0, ge=0, lt=50)
    """Robust footprint: drop this % of points each side."""
    traits: Literal["table", "llm"] = "table"
    """Where object traits come from: the curated table or an LLM (``llm``)."""
    traits_table: StrictStr = ""
    """Empty: the shipped config/traits.yaml."""
    llm: LlmTraitSettings = LlmTraitSettings()
    """The LLM trait endpoint (``traits: llm``)."""
    timeout_s: StrictFloat = Field(default=900.0, ge=1, le=86_400, json_schema_extra={"unit": "s"})
    """A whole exploration goal."""


class SemanticBackend(Backend, Protocol):
    """A backend that can also give a semantic view (the sim; a detector on a robot)."""

    def semantic_frame(self) -> SemanticFrame: ...


def trait_provider(settings: ExploreSettings) -> TraitProvider:
    """The curated table, or an LLM (cached, falling back to the table) when configured."""
    table = TableTraitProvider.from_yaml(settings.traits_table or DEFAULT_TABLE)
    if settings.traits == "llm":
        return LlmTraitProvider.from_settings(settings.llm, fallback=table)
    return table


# --- from pixels to points -------------------------------------------------------------


def frame_arrays(msg: SemanticFrame) -> tuple[NDArray[np.int16], NDArray[np.float32]]:
    """(semantic ids, depth in metres) of a semantic frame, each ``height × width``."""
    n = msg.width * msg.height
    sem = np.frombuffer(base64.b64decode(msg.semantic_b64), dtype="<i2")
    depth = np.frombuffer(base64.b64decode(msg.depth_b64), dtype="<f4")
    if sem.size != n or depth.size != n:
        raise SkillFailure(
            ErrorCode.BACKEND_ERROR,
            f"semantic_frame: arrays are not {msg.height}×{msg.width} "
            f"(semantic {sem.size}, depth {depth.size} values)",
        )
    return sem.reshape(msg.height, msg.width), depth.reshape(msg.height, msg.width)


def _ray_constants(msg: SemanticFrame) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per pixel, the camera ray scaled to unit optical depth: (forward, left, up) in the
    robot's level frame. A pixel at z-depth ``d`` is ``d`` times its ray."""
    f = (msg.width / 2.0) / math.tan(math.radians(msg.hfov_deg) / 2.0)
    u = (np.arange(msg.width) + 0.5 - msg.width / 2.0) / f
    v = (np.arange(msg.height) + 0.5 - msg.height / 2.0) / f
    left = np.broadcast_to(-u[None, :], (msg.height, msg.width))
    up_cam = np.broadcast_to(-v[:, None], (msg.height, msg.width))
    th = math.radians(msg.pitch_deg)
    # Tilt the optical axis by the pitch: forward and up mix, left is unchanged.
    forward = math.cos(th) - up_cam * math.sin(th)
    up = math.sin(th) + up_cam * math.cos(th)
    return np.asarray(forward), np.asarray(left, dtype=np.float64), np.asarray(up)


def object_points(
    msg: SemanticFrame, max_range_m: float = 50.0, min_pixels: int = 1
) -> dict[str, tuple[str, FloatArray]]:
    """Per object seen in the frame: (category, world points (n, 3) as x, y, z)."""
    sem, depth = frame_arrays(msg)
    fwd, left, up = _ray_constants(msg)
    c, s = math.cos(msg.pose.yaw), math.sin(msg.pose.yaw)
    out: dict[str, tuple[str, FloatArray]] = {}
    good = (depth > 0.0) & (depth <= max_range_m)
    for key, obj_id in msg.labels.items():
        try:
            sid = int(key)
        except ValueError:
            continue  # a label that is not an id cannot match any pixel
        mask = (sem == sid) & good
        if int(mask.sum()) < min_pixels:
            continue
        d = depth[mask].astype(np.float64)
        a, b = d * fwd[mask], d * left[mask]
        pts = np.stack(
            [msg.pose.x + c * a - s * b, msg.pose.y + s * a + c * b, msg.eye_height + d * up[mask]],
            axis=1,
        )
        out[obj_id] = (msg.categories.get(key, "unknown"), pts)
    return out


@dataclass
class ObjectTrack:
    """Everything seen of one object: the grid cells its points fell in, votes, extent."""

    id: str
    categories: Counter[str] = field(default_factory=Counter)
    cells: dict[tuple[int, int], int] = field(default_factory=dict)
    top: float = 0.0
    sightings: int = 0

    def add(self, category: str, points: FloatArray, cell_m: float) -> None:
        self.sightings += 1
        self.categories[category] += 1
        keys = np.floor(points[:, :2] / cell_m).astype(np.int64)
        uniq, counts = np.unique(keys, axis=0, return_counts=True)
        for (i, j), n in zip(uniq.tolist(), counts.tolist(), strict=True):
            self.cells[(i, j)] = self.cells.get((i, j), 0) + n
        self.top = max(self.top, float(points[:, 2].max()))

    @property
    def category(self) -> str:
        return self.categories.most_common(1)[0][0]

    def footprint(
        self, cell_m: float, percentile: float
    ) -> tuple[tuple[float, float], tuple[float, float]]:
        """(centre, size) of the robust axis-aligned extent of the observed surface.

        Surface points from every side seen together span the object; the centre of
        that span is less biased towards the first viewpoint than the mean point is.
        """
        xy = (np.array(list(self.cells), dtype=np.float64) + 0.5) * cell_m
        lo = np.percentile(xy, percentile, axis=0)
        hi = np.percentile(xy, 100.0 - percentile, axis=0)
        centre = (lo + hi) / 2.0
        # Cell centres span the object's extent to within one cell either way: unbiased.
        size = np.maximum(hi - lo, cell_m)
        return (float(centre[0]), float(centre[1])), (float(size[0]), float(size[1]))


class ObjectMap:
    """Fuses object sightings from semantic frames, one track per object id."""

    def __init__(self, settings: ExploreSettings | None = None) -> None:
        self.settings = settings or ExploreSettings()
        self.tracks: dict[str, ObjectTrack] = {}
        self.frames = 0

    def observe(self, msg: SemanticFrame) -> int:
        """Add one frame; returns how many objects it showed."""
        s = self.settings
        self.frames += 1
        seen = object_points(msg, s.max_range_m, s.min_pixels)
        for obj_id, (category, pts) in seen.items():
            self.tracks.setdefault(obj_id, ObjectTrack(obj_id)).add(category, pts, s.cell_m)
        return len(seen)

    def __len__(self) -> int:
        return len(self.tracks)

    def objects(
        self, grid: GridMap, places: PlacesGraph, traits: TraitProvider
    ) -> list[ObjectNode]:
        """The fused objects as P-DSG nodes (symbols are assigned by ``SceneGraph.build``)."""
        s = self.settings
        out: list[ObjectNode] = []
        for obj_id in sorted(self.tracks):
            t = self.tracks[obj_id]
            (x, y), size = t.footprint(s.cell_m, s.extent_percentile)
            room = grid.room_at(x, y) or places.room_of(x, y)
            category = t.category
            out.append(
                ObjectNode(
                    "",
                    obj_id,
                    category,
                    room,
                    (round(x, 3), round(y, 3)),
                    (round(size[0], 3), round(size[1], 3)),
                    round(t.top, 3),
                    traits.traits(category),
                    "observed",
                )
            )
        return out


# --- the skill -----------------------------------------------------------------------


class _LegContext(GoalContext):
    """The explore goal's context handed to one navigate leg: cancelling or timing out the
    exploration stops the leg, and the leg's own feedback stays quiet."""

    def __init__(self, parent: GoalContext, goal_id: str) -> None:
        super().__init__(parent._server, goal_id, parent.deadline, parent.origin)
        self.cancel_event = parent.cancel_event

    def feedback(self, data: Message) -> None:
        return None


class ExploreSkill:
    """Serves ``explore``: visit every room, look around, build and save the P-DSG."""

    def __init__(
        self,
        backend: SemanticBackend,
        navigate: NavigateSkill,
        settings: ExploreSettings | None = None,
        traits: TraitProvider | None = None,
        graph_path: str | Path | None = None,
    ) -> None:
        self.backend = backend
        self.navigate = navigate
        self.settings = settings or ExploreSettings()
        self._traits = traits
        self.graph_path = Path(graph_path).expanduser() if graph_path is not None else None
        self.last_graph: SceneGraph | None = None

    @property
    def traits(self) -> TraitProvider:
        if self._traits is None:
            self._traits = trait_provider(self.settings)
        return self._traits

    def execute(self, goal: ExploreGoal, ctx: GoalContext) -> ExploreResult:
        s = self.settings
        info = self.backend.info()
        grid = grid_from_info(info)
        places = PlacesGraph.build(grid, info.robot_radius)
        wanted = list(goal.rooms or grid.room_ids)
        unknown = [r for r in wanted if r not in grid.room_ids]
        if unknown:
            raise SkillFailure(ErrorCode.INVALID_GOAL, f"unknown rooms: {', '.join(unknown)}")
        seen = ObjectMap(s)
        pose = self.backend.pose()
        trajectory: list[tuple[float, float]] = [(pose.x, pose.y)]
        steps = 0
        visited: list[str] = []
        unreachable: dict[str, str] = {}
        self._look(seen)
        todo = list(wanted)
        while todo:
            ctx.check()
            # Nearest room next along the places graph; rooms the graph cannot reach
            # come last, nearest in a straight line, and are left to the planner.
            costs = places.costs_from(pose.x, pose.y, todo)
            if not np.isfinite(costs).any():
                costs = np.array([self._straight(places, pose, r) for r in todo])
            k = int(np.argmin(costs))
            room = todo.pop(k)
            ctx.feedback(
                ExploreFeedback(
                    room=room,
                    rooms_visited=len(visited),
                    rooms_total=len(wanted),
                    objects=len(seen),
                    steps=steps,
                )
            )
            if room not in places.viewpoints:
                unreachable[room] = "no free space for the robot in this room"
                continue
            vp = places.places[places.viewpoints[room]]
            pose, used, reason = self._drive(ctx, (vp.x, vp.y), seen, trajectory)
            steps += used
            if reason:
                unreachable[room] = reason
                continue
            pose, used = self._scan(ctx, seen, trajectory, pose)
            steps += used
            visited.append(room)
        ctx.feedback(
            ExploreFeedback(
                room="",
                rooms_visited=len(visited),
                rooms_total=len(wanted),
                objects=len(seen),
                steps=steps,
            )
        )
        room_types = dict(zip(info.room_ids, info.room_types, strict=False))
        heatmap = dict(info.heatmap) or {r: 1.0 for r in grid.room_ids}
        graph = SceneGraph.build(
            grid, places, room_types, seen.objects(grid, places, self.traits), heatmap
        )
        self.last_graph = graph
        saved = None
        if self.graph_path is not None:
            self.graph_path.parent.mkdir(parents=True, exist_ok=True)
            graph.save(self.graph_path)
            saved = str(self.graph_path)
        return ExploreResult(
            rooms_visited=visited,
            rooms_unreachable=unreachable,
            objects=len(graph.objects),
            frames=seen.frames,
            steps=steps,
            saved_to=saved,
            trajectory=[(round(x, 3), round(y, 3)) for x, y in trajectory],
            graph=graph.to_json() if goal.return_graph else None,
        )

    @staticmethod
    def _straight(places: PlacesGraph, pose: Pose, room: str) -> float:
        vp = places.places[places.viewpoints[room]] if room in places.viewpoints else None
        return math.inf if vp is None else math.dist((pose.x, pose.y), (vp.x, vp.y))

    def _look(self, seen: ObjectMap) -> None:
        seen.observe(self.backend.semantic_frame())

    def _drive(
        self,
        ctx: GoalContext,
        target: tuple[float, float],
        seen: ObjectMap,
        trajectory: list[tuple[float, float]],
    ) -> tuple[Pose, int, str]:
        """Legs of the navigate skill towards ``target``, a look after each.

        Returns (pose, steps used, "" or why the room was given up)."""
        s = self.settings
        used = 0
        leg = 0
        while True:
            leg += 1
            nav_goal = NavigateGoal(target=target, max_steps=s.leg_steps)
            try:
                res = self.navigate.execute(nav_goal, _LegContext(ctx, f"{ctx.goal_id}-nav{leg}"))
            except SkillFailure as exc:
                if exc.code in (ErrorCode.CANCELLED, ErrorCode.TIMEOUT, ErrorCode.BUDGET_EXHAUSTED):
                    raise
                if isinstance(exc.partial, NavigateResult):
                    used += exc.partial.steps
                log.warning("explore: giving up a room: %s %s", exc.code, exc)
                return self.backend.pose(), used, f"{exc.code}: {exc}"
            used += res.steps
            pose = res.pose
            trajectory.append((pose.x, pose.y))
            self._look(seen)
            if res.arrived:
                return pose, used, ""
            if used >= s.max_steps_per_room:
                return pose, used, f"not reached within {s.max_steps_per_room} steps"

    def _scan(
        self, ctx: GoalContext, seen: ObjectMap, trajectory: list[tuple[float, float]], pose: Pose
    ) -> tuple[Pose, int]:
        info = self.backend.info()
        turns = math.ceil(self.settings.scan_deg / info.turn_deg - 1e-9)
        for i in range(turns):
            ctx.check()
            reply = self.backend.step("turn_left")
            if reply.error:
                raise refused(reply, "turn_left")
            pose = reply.pose
            if (i + 1) % self.settings.look_every_turns == 0:
                self._look(seen)
        trajectory.append((pose.x, pose.y))
        return pose, turns
