"""The base driver contract: pure pursuit, the simulator's kinematic base, navigate through it."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import numpy as np
import pytest
import zenoh

from interfaces.action import SkillFailure
from interfaces.backend import ZenohBackend
from interfaces.base_driver import BaseDriverClient
from interfaces.keys import Keys
from interfaces.messages import NavigateGoal, NavigateResult, ScanGoal
from robot_app.explore import exploration_episode
from sim_backend.kinematic_base import KinematicBase
from sim_backend.scene import Scene
from sim_backend.server import SimBackendServer
from sim_backend.world import SimWorld
from skills.navigate import NavigateSkill
from skills.path_follower import FollowerSettings, pure_pursuit
from skills.robot_backend import RobotBackend
from skills.scan import ScanSkill
from world_model.maps import grid_from_info


def test_pure_pursuit_steers_towards_the_path() -> None:
    s = FollowerSettings()
    v, w = pure_pursuit((0.0, 0.0, 0.0), [(0.0, 0.0), (3.0, 0.0)], s)
    assert v > 0.1 and abs(w) < 1e-6
    v, w = pure_pursuit((0.0, 0.0, 0.0), [(0.0, 0.0), (1.0, 0.3), (3.0, 1.0)], s)
    assert v > 0 and w > 0  # the path bends left: turn left
    v, w = pure_pursuit((0.0, 0.0, 0.0), [(0.0, 0.0), (-2.0, 0.0)], s)
    assert v == 0.0 and abs(w) == pytest.approx(s.max_angular)  # behind: turn in place first


def open_spot(backend: RobotBackend, room: str) -> tuple[float, float]:
    """The most open point of ``room`` on the robot's map."""
    grid = grid_from_info(backend.info())
    clearance = np.where(grid.room_index == grid.room_ids.index(room), grid.clearance(), 0.0)
    cell = np.unravel_index(int(np.argmax(clearance)), clearance.shape)
    return grid.to_world((int(cell[0]), int(cell[1])))


class _Ctx:
    def check(self) -> None:
        return None

    def feedback(self, **data: object) -> None:
        return None


@pytest.fixture
def robot(
    session: zenoh.Session, example_scene: Scene
) -> Iterator[tuple[SimWorld, KinematicBase, RobotBackend]]:
    keys = Keys()
    world = SimWorld(example_scene, exploration_episode(example_scene))
    sim = SimBackendServer(session, keys, world)  # only for the maps it hands out
    home = ZenohBackend(session, keys).info()
    sim.close()
    base = KinematicBase(session, keys, world)
    client = BaseDriverClient(session, keys)
    backend = RobotBackend(session, keys, home, client)
    try:
        yield world, base, backend
    finally:
        backend.close()
        client.close()
        base.close()


def test_navigate_follows_its_path_through_the_continuous_base(
    robot: tuple[SimWorld, KinematicBase, RobotBackend], example_scene: Scene
) -> None:
    world, base, backend = robot
    nav = NavigateSkill(backend, follower=backend.follower)
    target = open_spot(backend, "office")
    goal = NavigateGoal(target=target, max_steps=12)
    t0 = time.monotonic()
    result = None
    for _ in range(20):  # legs, as the tree drives them
        result = nav.execute(goal, _Ctx())  # type: ignore[arg-type]
        if result.arrived:
            break
    assert result is not None and result.arrived, result
    assert math.dist((world.x, world.y), target) < 0.5
    assert base.bumps == 0
    assert time.monotonic() - t0 < 90
    # A 90° scan turns the robot by 90° (closed-loop on odometry).
    yaw0 = world.yaw
    ScanSkill(backend, backend.follower).execute(
        ScanGoal(degrees=90),
        _Ctx(),  # type: ignore[arg-type]
    )
    assert abs(math.degrees(math.remainder(world.yaw - yaw0, 2 * math.pi)) - 90) < 4


def test_the_base_stops_when_commands_stop(
    robot: tuple[SimWorld, KinematicBase, RobotBackend],
) -> None:
    world, base, backend = robot
    backend.base.send(0.3, 0.0)
    end = time.monotonic() + 5
    while backend.base.odom().linear < 0.05 and time.monotonic() < end:
        time.sleep(0.02)
    assert backend.base.odom().linear >= 0.05
    # No more commands: the deadman (0.5 s) stops the wheels.
    deadline = time.monotonic() + base.settings.deadman_s + 1.5
    while backend.base.odom().linear > 0.0 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert backend.base.odom().linear == 0.0


def test_driving_into_a_wall_presses_the_bumper_and_forward_is_refused(
    robot: tuple[SimWorld, KinematicBase, RobotBackend],
) -> None:
    world, base, backend = robot
    client = backend.base
    end = time.monotonic() + 30
    while not ((now := client.safety()) and now.bumper) and time.monotonic() < end:
        client.send(0.4, 0.0)  # straight ahead, whatever is there
        time.sleep(0.05)
    safety = client.safety()
    assert safety is not None and safety.bumper and base.bumps == 1
    assert world.grid.is_free(world.x, world.y, world.settings.robot_radius)  # never inside
    x, y = world.x, world.y
    for _ in range(10):
        client.send(0.4, 0.0)
        time.sleep(0.05)
    assert math.dist((x, y), (world.x, world.y)) < 0.01  # pressed: no forward motion
    # The follower turns a pressed bumper into COLLISION, for the tree to back off.
    with pytest.raises(SkillFailure) as failure:
        backend.follower.turn(math.pi / 2, _Ctx())
    assert failure.value.code == "COLLISION"
    # A navigate leg that fails on the base still says how far it got, typed.
    nav = NavigateSkill(backend, follower=backend.follower)
    with pytest.raises(SkillFailure) as nav_failure:
        nav.execute(NavigateGoal(target=open_spot(backend, "office"), max_steps=12), _Ctx())  # type: ignore[arg-type]
    partial = nav_failure.value.partial
    assert nav_failure.value.code in ("COLLISION", "PLAN_FAILED"), nav_failure.value
    assert isinstance(partial, NavigateResult) and not partial.arrived
    assert math.dist((partial.pose.x, partial.pose.y), (world.x, world.y)) < 0.05
