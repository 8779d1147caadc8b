"""Putting the components together: backend, skills, world model, perception, tree.

Every component talks only over Zenoh, so the same functions start them all
in one process on one embedded session (the demo, the benchmark, most tests)
or each in its own process on loopback TCP (``home-emergency run --only …``).
"""

from __future__ import annotations

import functools
import hashlib
import logging
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import zenoh

from behaviours.context import TreeContext
from interfaces.action import ActionServer
from interfaces.backend import ZenohBackend
from interfaces.keys import Keys
from interfaces.messages import ALERT, EXPLORE, LISTEN, NAVIGATE, SCAN, VERIFY, Outcome
from interfaces.security import AlertSigner
from interfaces.session import Security, ZenohSettings, open_session, security_of
from perception.classifier import ClassifierSettings, load_classifier
from perception.listen import AudioPipeline, DirectionSettings, ListenSkill
from perception.triggers import TriggerRules, TriggerSettings
from robot_app.config import AppConfig, ConfigError, build, config_dir, read_yaml
from robot_app.runner import TreeRunner
from sim_backend.episode import Episode
from sim_backend.scene import Scene
from sim_backend.server import SimBackendServer
from sim_backend.world import SimSettings, SimWorld
from skills.alert import AlertSkill, Outbox
from skills.navigate import NavigateSkill
from skills.scan import ScanSkill
from skills.verify import SimVerifier, VerifySkill, VlmVerifier
from world_model.inference import SourceInference
from world_model.inference_options import InferenceOptions, preset
from world_model.maps import GridMap, grid_from_info
from world_model.pdsg import ObjectNode, SceneGraph
from world_model.places import PlacesGraph
from world_model.service import WorldModelService
from world_model.traits import TableTraitProvider, TraitProvider, object_traits

log = logging.getLogger(__name__)

COMPONENTS = ("backend", "skills", "world_model", "perception", "tree")


def inference_options(cfg: AppConfig, name: str | None = None) -> InferenceOptions:
    """The named preset (``inference.preset`` unless ``name``) with the config's overrides."""
    if name is not None:
        return preset(name)
    return replace(preset(cfg.inference.preset), **cfg.inference.options)


def scene_objects(scene: Scene, traits: TraitProvider) -> list[ObjectNode]:
    """Objects as the world model knows them when taken from a scene file (``source="given"``)."""
    return [
        ObjectNode(
            "",
            o.id,
            o.category,
            o.room,
            o.position,
            o.size,
            o.height,
            object_traits(o, traits),
            "given",
        )
        for o in scene.objects
    ]


@functools.cache
def default_traits() -> TableTraitProvider:
    return TableTraitProvider.from_yaml(config_dir() / "traits.yaml")


_PLACES: dict[tuple[str, float], PlacesGraph] = {}


def places_for(grid: GridMap, radius: float) -> PlacesGraph:
    """The places graph of a map, built once per map in this process (benchmark workers
    run many episodes in one home; the graph depends only on the map and the radius)."""
    digest = hashlib.blake2b(digest_size=16)
    for part in (
        grid.occupied.tobytes(),
        grid.room_index.tobytes(),
        repr((grid.origin, grid.resolution, grid.shape, grid.room_ids)).encode(),
    ):
        digest.update(part)
    key = (digest.hexdigest(), round(radius, 4))
    if key not in _PLACES:
        if len(_PLACES) >= 8:
            _PLACES.pop(next(iter(_PLACES)))
        _PLACES[key] = PlacesGraph.build(grid, radius)
    return _PLACES[key]


@dataclass
class Stack:
    """Components started by :func:`start`; :meth:`close` stops them in reverse order."""

    session: zenoh.Session
    keys: Keys
    owns_session: bool
    parts: list[Any] = field(default_factory=list)
    world: SimWorld | None = None
    world_model: WorldModelService | None = None
    navigate: NavigateSkill | None = None
    outbox: Outbox | None = None
    security: Security = field(default_factory=Security)

    def close(self) -> None:
        for part in reversed(self.parts):
            try:
                part.close()
            except Exception:  # closing must go on for the others
                log.exception("closing %s failed", type(part).__name__)
        self.parts.clear()
        if self.owns_session:
            self.session.close()  # type: ignore[no-untyped-call]


def start_backend(
    stack: Stack, scene: Scene, episode: Episode, sim: SimSettings | None = None
) -> SimWorld:
    world = SimWorld(scene, episode, sim)
    stack.parts.append(SimBackendServer(stack.session, stack.keys, world))
    stack.world = world
    return world


def start_skills(
    stack: Stack,
    cfg: AppConfig,
    state_dir: Path | str | None = None,
    explore_graph_path: Path | str | None = None,
    explore_settings: Any = None,
    traits: TraitProvider | None = None,
) -> None:
    """navigate, scan, verify, alert and explore, acting through the backend on the network."""
    s, k = stack.session, stack.keys
    backend = ZenohBackend(s, k)
    nav_cfg = cfg.navigation
    navigate = NavigateSkill(
        backend, nav_cfg.planner, nav_cfg.plan_time_s, nav_cfg.clearance_margin, seed=nav_cfg.seed
    )
    stack.navigate = navigate
    stack.parts.append(ActionServer(s, k, NAVIGATE, navigate.execute))
    stack.parts.append(ActionServer(s, k, SCAN, ScanSkill(backend).execute))
    if cfg.verify.backend == "vlm":
        from perception.vlm import VlmClient, VlmSettings

        vlm_settings = build(VlmSettings, cfg.sections.get("vlm", {}), "config", prefix="vlm.")
        verifier: Any = VlmVerifier(backend, VlmClient(vlm_settings))
    else:
        verifier = SimVerifier(s, k, cfg.verify.timeout_s)
    stack.parts.append(
        ActionServer(s, k, VERIFY, VerifySkill(backend, verifier, cfg.alert.include_image).execute)
    )
    outbox_path = (
        ":memory:" if state_dir is None else Path(state_dir).expanduser() / "alerts.sqlite"
    )
    outbox = Outbox(outbox_path)
    stack.outbox = outbox
    sec = stack.security
    alert = AlertSkill(
        s,
        k,
        outbox,
        cfg.alert.resend_s,
        # Alerts are signed with this process's certificate, and on an authenticated
        # network the access control lets only the monitor role acknowledge.
        signer=AlertSigner.from_files(sec.tls) if sec.tls is not None else None,
        ack_role="monitor" if sec.authenticated else "",
    )
    stack.parts.append(outbox)
    stack.parts.append(alert)
    stack.parts.append(ActionServer(s, k, ALERT, alert.execute))
    from robot_app import explore as explore_cmd
    from skills.explore import ExploreSkill

    graph_path = explore_graph_path
    if graph_path is None and state_dir is not None:
        graph_path = Path(state_dir).expanduser() / "pdsg.json"
    settings = explore_settings or explore_cmd.explore_settings(cfg)
    explore = ExploreSkill(backend, navigate, settings, traits, graph_path)
    stack.parts.append(ActionServer(s, k, EXPLORE, explore.execute))


def trigger_settings(cfg: AppConfig) -> TriggerSettings:
    """The ``triggers`` section of the robot config, else the shipped ``config/triggers.yaml``."""
    if "triggers" in cfg.sections:
        doc, source = cfg.sections["triggers"], "robot config"
    else:
        path = config_dir() / "triggers.yaml"
        doc, source = read_yaml(path).get("triggers"), str(path)
    try:
        return TriggerSettings.from_dict(doc)
    except ValueError as exc:
        raise ConfigError(f"{source}: {exc}") from exc


def start_perception(stack: Stack, cfg: AppConfig, mode: str = "step") -> ListenSkill:
    s, k = stack.session, stack.keys
    section = cfg.sections.get("perception", {}) or {}
    classifier = load_classifier(
        build(ClassifierSettings, section.get("classifier", {}), "config", "perception.classifier.")
    )
    triggers = trigger_settings(cfg)
    direction = build(
        DirectionSettings, section.get("direction", {}), "config", "perception.direction."
    )
    pipeline = AudioPipeline(classifier, TriggerRules(triggers), direction)
    backend = ZenohBackend(s, k) if mode == "step" else None
    listen = ListenSkill(s, k, pipeline, backend, mode)
    stack.parts.append(listen)
    stack.parts.append(ActionServer(s, k, LISTEN, listen.execute))
    return listen


def build_world_model(
    session: zenoh.Session,
    keys: Keys,
    cfg: AppConfig,
    objects: list[ObjectNode],
    room_types: dict[str, str],
) -> SourceInference:
    """The P-DSG for the backend's maps and heatmap, and its inference engine."""
    info = ZenohBackend(session, keys).info()
    grid = grid_from_info(info)
    places = places_for(grid, info.robot_radius)
    graph = SceneGraph.build(grid, places, room_types, objects, info.heatmap)
    return SourceInference(graph, places, inference_options(cfg))


def start_world_model(
    stack: Stack,
    cfg: AppConfig,
    scene: Scene,
    traits: TraitProvider | None = None,
    objects: list[ObjectNode] | None = None,
) -> WorldModelService:
    """The world model service; ``objects`` from an exploration, else the scene file's (given)."""
    room_types = {r.id: r.type for r in scene.rooms}
    if objects is None:
        objects = scene_objects(scene, traits or default_traits())
    inference = build_world_model(stack.session, stack.keys, cfg, objects, room_types)
    backend = ZenohBackend(stack.session, stack.keys)

    def robot_position() -> tuple[float, float]:
        pose = backend.pose()
        return (pose.x, pose.y)

    service = WorldModelService(
        stack.session,
        stack.keys,
        inference,
        mode=cfg.inference.preset,
        robot_position=robot_position,
    )
    stack.parts.append(service)
    stack.world_model = service
    return service


def new_stack(
    zenoh_settings: ZenohSettings | None = None, session: zenoh.Session | None = None
) -> Stack:
    settings = zenoh_settings or ZenohSettings()
    keys = Keys(settings.robot_id, settings.namespace)
    if session is not None:
        return Stack(session, keys, owns_session=False)
    return Stack(open_session(settings), keys, owns_session=True, security=security_of(settings))


@dataclass
class EpisodeRun:
    """What one episode run produced, for the demo, the tests and the benchmark."""

    outcome: Outcome | None
    world: SimWorld
    runner_incident: Any
    ticks: int
    wall_s: float


def run_episode(
    scene: Scene,
    episode: Episode,
    cfg: AppConfig,
    sim: SimSettings | None = None,
    session: zenoh.Session | None = None,
    max_wall_s: float = 120.0,
    objects: list[ObjectNode] | None = None,
) -> EpisodeRun:
    """One episode, every component in this process, all talking over Zenoh.

    ``objects``: what the world model knows of the home's objects (from an
    exploration, see :func:`robot_app.explore.cached_graph`); default the scene file's.
    """
    import time

    t0 = time.perf_counter()
    stack = new_stack(session=session)
    try:
        world = start_backend(stack, scene, episode, sim)
        start_skills(stack, cfg)
        start_perception(stack, cfg)
        start_world_model(stack, cfg, scene, objects=objects)
        context = TreeContext(stack.session, stack.keys, cfg.tree)
        runner = TreeRunner(context)
        try:
            runner.setup()
            # An episode whose sound has ended unheard can never start an incident.
            outcome = runner.run(
                until=lambda r: r.outcome is not None,
                max_wall_s=max_wall_s,
                stop=lambda: not runner.incident.active and world.nothing_more_to_hear(),
            )
            incident = runner.incident
            ticks = runner.ticks
        finally:
            runner.shutdown()
            context.close()
    finally:
        stack.close()
    return EpisodeRun(outcome, world, incident, ticks, time.perf_counter() - t0)
