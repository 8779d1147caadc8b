"""Putting the components together: backend, skills, world model, perception, tree.

Every component talks only over Zenoh, so the same functions start them all
in one process on one embedded session (the demo, the benchmark, most tests)
or each in its own process on loopback TCP (``home-emergency run --only …``).
"""

from __future__ import annotations

import functools
import hashlib
import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import zenoh

from behaviours.context import TreeContext
from interfaces.action import ActionServer
from interfaces.backend import Backend, ZenohBackend
from interfaces.keys import Keys
from interfaces.messages import (
    ALERT,
    EXPLORE,
    LISTEN,
    NAVIGATE,
    SCAN,
    VERIFY,
    AlertAck,
    BackendInfo,
    Health,
    Outcome,
)
from interfaces.security import AlertSigner
from interfaces.session import JSON, Security, ZenohSettings, open_session, security_of
from perception.classifier import load_classifier
from perception.listen import AudioPipeline, ListenSkill
from perception.triggers import TriggerRules, TriggerSettings
from robot_app.config import AppConfig, config_dir, triggers_of
from robot_app.runner import TreeRunner
from sim_backend.episode import Episode
from sim_backend.scene import Scene
from sim_backend.server import SimBackendServer
from sim_backend.world import SimSettings, SimWorld
from skills.alert import AlertSkill, Outbox
from skills.navigate import NavigateSkill
from skills.robot_backend import RobotBackend
from skills.scan import ScanSkill
from skills.verify import SimVerifier, VerifySkill, VlmVerifier
from world_model.home_map import load_home_map_or_backup
from world_model.inference import SourceInference
from world_model.inference_options import InferenceOptions, preset
from world_model.maps import GridMap, grid_from_info
from world_model.pdsg import GraphFileError, ObjectNode, SceneGraph
from world_model.places import PlacesGraph
from world_model.service import WorldModelService
from world_model.settings import options_of
from world_model.traits import TableTraitProvider, TraitProvider, object_traits

log = logging.getLogger(__name__)

COMPONENTS = ("backend", "skills", "world_model", "perception", "tree")


def inference_options(cfg: AppConfig, name: str | None = None) -> InferenceOptions:
    """The named preset (``inference.preset`` unless ``name``) with the config's overrides."""
    if name is not None:
        return preset(name)
    return options_of(cfg.inference)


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
    backend: Backend | None = None,
) -> None:
    """navigate, scan, verify, alert and explore, acting through ``backend``.

    Default: the backend on the network (the simulator). The robot composition
    passes a :class:`~skills.robot_backend.RobotBackend`: the skills then drive
    the continuous base and verify with the VLM.
    """
    s, k = stack.session, stack.keys
    if backend is None:
        backend = ZenohBackend(s, k)
    follower = backend.follower if isinstance(backend, RobotBackend) else None
    nav_cfg = cfg.navigation
    navigate = NavigateSkill(
        backend,
        nav_cfg.planner,
        nav_cfg.plan_iterations,
        nav_cfg.clearance_margin,
        seed=nav_cfg.seed,
        follower=follower,
    )
    stack.navigate = navigate
    stack.parts.append(ActionServer(s, k, NAVIGATE, navigate.execute))
    stack.parts.append(ActionServer(s, k, SCAN, ScanSkill(backend, follower).execute))
    if cfg.verify.backend == "vlm" or follower is not None:
        from perception.vlm import VlmClient

        verifier: Any = VlmVerifier(backend, VlmClient(cfg.vlm))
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
    if cfg.integrations.mqtt is not None or cfg.integrations.webhook is not None:
        from robot_app.integrations import from_config

        def publish_ack(alert_id: str, by: str) -> None:
            # An acknowledgement made in Home Assistant or by a webhook receiver:
            # monitors show it, the alert skill stops resending.
            s.put(k.alert_ack, AlertAck(alert_id=alert_id, by=by).encode(), encoding=JSON)

        forwarder = from_config(cfg.integrations, k.robot_id, outbox, publish_ack)
        if forwarder is not None:
            stack.parts.append(forwarder)
    stack.parts.append(ActionServer(s, k, ALERT, alert.execute))
    from robot_app import explore as explore_cmd
    from skills.explore import ExploreSkill

    graph_path = explore_graph_path
    if graph_path is None and state_dir is not None:
        graph_path = Path(state_dir).expanduser() / "pdsg.json"
    settings = explore_settings or explore_cmd.explore_settings(cfg)
    # Exploring needs a semantic view: the simulator's; on a robot the goal fails saying so.
    explore = ExploreSkill(backend, navigate, settings, traits, graph_path)  # type: ignore[arg-type]
    stack.parts.append(ActionServer(s, k, EXPLORE, explore.execute))


def trigger_settings(cfg: AppConfig) -> TriggerSettings:
    """The ``triggers`` section of the robot config, else the shipped ``config/triggers.yaml``."""
    return triggers_of(cfg)


def start_perception(stack: Stack, cfg: AppConfig, mode: str = "step") -> ListenSkill:
    """The listen skill: ``step`` asks the backend for each window (the simulator),
    ``stream`` classifies the microphone's continuous stream (the robot)."""
    s, k = stack.session, stack.keys
    classifier = load_classifier(cfg.perception.classifier)
    triggers = trigger_settings(cfg)
    direction = cfg.perception.direction
    if mode == "stream" and direction.method == "privileged":
        # Only the simulator knows the pseudo-truth; a robot uses its microphone array.
        log.info("direction: no pseudo-truth on a robot; using the loudest microphone")
        direction = direction.model_copy(update={"method": "loudest_mic"})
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
    service = WorldModelService(stack.session, stack.keys, inference, mode=cfg.inference.preset)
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
                stop=lambda: not runner.active and world.nothing_more_to_hear(),
            )
            incident = runner.incident
            ticks = runner.ticks
        finally:
            runner.shutdown()
            context.close()
    finally:
        stack.close()
    return EpisodeRun(outcome, world, incident, ticks, time.perf_counter() - t0)


# --- the robot composition: a real base and real sensors, no simulator ----------------


@dataclass
class Problem:
    """A missing piece: one line for the log and a health state for the network."""

    component: str
    state: Literal["ok", "degraded", "dead", "deaf"]  # a microphone: "deaf"; "ok": back
    message: str
    # False when the component reports its own health (the microphone does, and recovers).
    publish: bool = True


def publish_problems(stack: Stack, problems: list[Problem]) -> None:
    """Say each problem on ``health/<component>`` (repeated: late subscribers hear it too)."""
    for p in problems:
        if not p.publish:
            continue
        health = Health(component=p.component, state=p.state, t=time.time(), message=p.message)
        stack.session.put(stack.keys.health(p.component), health.encode())


def start_microphone(stack: Stack, cfg: AppConfig) -> Problem | None:
    from perception.microphone import (
        MicrophoneBackend,
        MicrophoneUnavailable,
        sounddevice_factory,
    )
    from perception.wav_source import PREFIX, WavInputStream

    settings = cfg.microphone
    try:
        if isinstance(settings.device, str) and settings.device.startswith(PREFIX):
            factory: Any = WavInputStream
        else:
            factory = sounddevice_factory()
    except MicrophoneUnavailable as exc:
        return Problem(settings.component, "deaf", f"no microphone: {exc}")
    mic = MicrophoneBackend(settings, stack.session, stack.keys, factory)
    mic.start()
    stack.parts.append(mic)
    # A device that does not open reports deaf at once; say it in one line (it retries).
    end = time.monotonic() + 1.0
    while mic.state == "deaf" and mic.counters.extra.get("open_failures", 0) == 0:
        if time.monotonic() > end:
            break
        time.sleep(0.05)
    if mic.state == "deaf" and mic.counters.extra.get("open_failures", 0):
        return Problem(
            settings.component,
            "deaf",
            f"no microphone: {mic.health().message}; retrying, the robot cannot hear",
            publish=False,
        )
    return None


class CameraStarter:
    """Opens the camera, and keeps trying every few seconds while it cannot."""

    def __init__(self, stack: Stack, cfg: AppConfig, pose: Any) -> None:
        self.stack = stack
        self.settings = cfg.camera
        self.pose = pose
        self.camera: Any = None
        self.problem: Problem | None = None
        self._stop = threading.Event()
        if not self._try():
            self._thread = threading.Thread(target=self._retry, name="camera-open", daemon=True)
            self._thread.start()

    def _try(self) -> bool:
        import cv2

        from perception.camera import CameraBackend, CameraUnavailable

        # OpenCV's own warnings for a missing device would repeat at every retry.
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)

        try:
            cam = CameraBackend(self.settings, self.stack.session, self.stack.keys, self.pose)
        except CameraUnavailable as exc:
            self.problem = Problem(self.settings.component, "dead", f"no camera: {exc}")
            return False
        cam.start()
        self.camera, self.problem = cam, None
        return True

    def _retry(self) -> None:
        while not self._stop.wait(5.0):
            if self._try():
                log.info("camera: opened %r", self.settings.device)
                return

    def close(self) -> None:
        self._stop.set()
        if self.camera is not None:
            self.camera.close()


def vlm_problem(cfg: AppConfig) -> Problem | None:
    """A quick look at the VLM endpoint (``GET /v1/models``): down is a problem, not a stop."""
    import urllib.error
    import urllib.request

    vlm = cfg.vlm
    url = vlm.base_url.rstrip("/").removesuffix("/v1") + "/v1/models"
    try:
        with urllib.request.urlopen(url, timeout=min(3.0, vlm.timeout_s)):
            return None
    except urllib.error.HTTPError:
        return None  # it answers (some servers have no /models): good enough
    except (urllib.error.URLError, OSError, ValueError) as exc:
        reason = getattr(exc, "reason", exc)
        return Problem(
            "vlm",
            "degraded",
            f"VLM endpoint {vlm.base_url} not answering ({reason}); "
            "what the robot sees will be reported as unverified",
        )


def load_home(state: Path) -> tuple[BackendInfo, SceneGraph | None]:
    """The stored map (required) and P-DSG (optional) of the home; HomeMapError if no map."""
    home = load_home_map_or_backup(state / "map.json")
    try:
        graph: SceneGraph | None = SceneGraph.load_or_backup(state / "pdsg.json")
    except GraphFileError as exc:
        log.warning("no usable P-DSG (%s): the world model starts from the map alone", exc)
        graph = None
    return home, graph


def start_robot_backend(stack: Stack, cfg: AppConfig, home: BackendInfo) -> RobotBackend:
    from interfaces.base_driver import BaseDriverClient

    base = BaseDriverClient(stack.session, stack.keys)
    stack.parts.append(base)
    robot = RobotBackend(stack.session, stack.keys, home, base, cfg.follower)
    stack.parts.append(robot)
    return robot


def start_robot_world_model(
    stack: Stack,
    cfg: AppConfig,
    home: BackendInfo,
    graph: SceneGraph | None,
    state: Path,
    backend: RobotBackend,
) -> WorldModelService:
    """The world model from the stored map and P-DSG, learning the routine as it runs."""
    from world_model.routine import RoutineModel
    from world_model.routine_recorder import RoutineRecorder

    grid = grid_from_info(home)
    places = places_for(grid, home.robot_radius)
    room_types = dict(zip(home.room_ids, home.room_types, strict=False))
    if graph is None or set(graph.room_ids) != set(grid.room_ids):
        if graph is not None:
            log.warning("the P-DSG's rooms do not match the map's: rebuilt from the map")
        graph = SceneGraph.build(grid, places, room_types, [], home.heatmap)
    routine = RoutineModel(
        state / "routine.sqlite",
        graph.room_ids,
        prior_heatmap=dict(graph.person().room_probs),
        settings=cfg.routine,
    )
    recorder = RoutineRecorder(stack.session, stack.keys, routine)
    stack.parts.append(recorder)

    service = WorldModelService(
        stack.session,
        stack.keys,
        SourceInference(graph, places, inference_options(cfg)),
        mode=cfg.inference.preset,
        person_prior=recorder.prior,
        on_observation=recorder.on_observation,
    )
    stack.parts.append(service)
    stack.world_model = service
    return service
