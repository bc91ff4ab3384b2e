"""The simulator's physics (envs/robots.py): actuator models, Fossen damping, current, the Husky's
twist tracking, the per-substep integration documented in the module, shore contacts, and the
robots' left-right symmetry."""

import math

import numpy as np
import pytest
from conftest import held_actions, simulate

from envs.lakes import Lake
from envs.lidar import distance_to_segments
from envs.params import CONTROL_DT, SUBSTEP_DT, HeronParams, HuskyParams
from envs.robots import (
    ROBOT_CLASSES,
    Heron,
    Husky,
    lag_gain,
    make_robot,
    piecewise_linear,
    slew,
)

HERON = HeronParams()
HUSKY = HuskyParams()


def circle_segments(radius: float = 60.0, n: int = 400) -> np.ndarray:
    """A circular shore (n, 2, 2) centred on the origin."""
    theta = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    points = radius * np.stack([np.cos(theta), np.sin(theta)], axis=1)
    return np.stack([points, np.roll(points, -1, axis=0)], axis=1)


OPEN_WATER = circle_segments()


def run(robot, action: tuple[float, float], seconds: float) -> list[bool]:
    """Hold ``action`` for ``seconds``; the collision flag of each control step."""
    return [robot.step(*action) for _ in range(round(seconds / CONTROL_DT))]


def test_slew_and_lag_primitives():
    assert slew(0.0, 1.0, 0.2) == pytest.approx(0.2)
    assert slew(0.5, -1.0, 0.2) == pytest.approx(0.3)
    assert slew(0.5, 0.55, 0.2) == pytest.approx(0.55)
    assert lag_gain(0.05) == pytest.approx(1.0 - math.exp(-SUBSTEP_DT / 0.05))


def test_piecewise_linear_equals_np_interp():
    xs, ys = HERON.thrust_cmd, HERON.thrust_newton
    for x in np.linspace(-1.3, 1.3, 263):
        assert piecewise_linear(float(x), xs, ys) == pytest.approx(np.interp(x, xs, ys), abs=1e-12)


def test_heron_command_is_slew_limited_and_thrust_lags():
    heron = Heron(OPEN_WATER, (0.0, 0.0, 0.0))
    heron._actuate(1.0, -1.0)
    assert heron.command == pytest.approx([0.2, -0.2])
    alpha = lag_gain(HERON.thrust_lag)
    assert heron.thrust == pytest.approx([alpha * 2.24, -alpha * 1.4])  # map(±0.2) = 2.24, −1.4
    for _ in range(4):
        heron._actuate(1.0, -1.0)
    assert heron.command == pytest.approx([1.0, -1.0])
    before = np.array(heron.thrust) - np.array([33.6, -19.88])
    heron._actuate(1.0, -1.0)  # the command has arrived: the error decays by exp(−h/τ)
    after = np.array(heron.thrust) - np.array([33.6, -19.88])
    np.testing.assert_allclose(after, before * (1.0 - alpha), rtol=1e-12)


def heron_substep_reference(
    nu: np.ndarray, thrust: np.ndarray, current_body: np.ndarray, k: float
) -> np.ndarray:
    """The documented closed form of one substep without contact: ν⁺_xy = Rot(−r h)(ν_xy +
    h f(ν)/m), r⁺ = r + h n(ν)/I (Fossen, zero added mass, damping relative to the water)."""
    h, (u, v, r) = SUBSTEP_DT, nu
    u_r, v_r = u - current_body[0], v - current_body[1]
    (xu, yv, nr), (xuu, yvv, nrr) = HERON.linear_damping, HERON.quadratic_damping
    fx = thrust.sum() - k * (xu + xuu * abs(u_r)) * u_r
    fy = -k * (yv + yvv * abs(v_r)) * v_r
    n = HERON.thruster_y * (thrust[1] - thrust[0]) - k * (nr + nrr * abs(r)) * r
    ux, vy = u + h * fx / HERON.mass, v + h * fy / HERON.mass
    c, s = math.cos(r * h), math.sin(r * h)
    return np.array([c * ux + s * vy, -s * ux + c * vy, r + h * n / HERON.inertia])


def test_heron_substep_matches_documented_fossen_update():
    yaw, k, current = 0.7, 2.0, np.array([0.3, -0.2])
    heron = Heron(OPEN_WATER, (1.0, 2.0, yaw), damping_scale=k, current=tuple(current))
    heron.body.velocity = (0.8 * math.cos(yaw) + 0.3 * math.sin(yaw),
                           0.8 * math.sin(yaw) - 0.3 * math.cos(yaw))  # ν = (0.8, −0.3)
    heron.body.angular_velocity = 0.4
    heron.command, heron.thrust = [0.5, 0.3], [15.0, 6.0]
    nu = np.array(heron.body_velocity)
    position = np.array(heron.body.position)
    world_velocity = np.array(heron.body.velocity)

    heron._actuate(0.5, 0.3)  # command already there: only the thrust lags further
    thrust = np.array(heron.thrust)
    heron.space.step(SUBSTEP_DT)

    c, s = math.cos(yaw), math.sin(yaw)
    current_body = np.array([c * current[0] + s * current[1], -s * current[0] + c * current[1]])
    expected = heron_substep_reference(nu, thrust, current_body, k)
    np.testing.assert_allclose(heron.body_velocity, expected, atol=1e-12)
    # positions move first, with the velocity at the start of the substep
    np.testing.assert_allclose(heron.body.position, position + SUBSTEP_DT * world_velocity)
    assert heron.pose[2] == pytest.approx(yaw + SUBSTEP_DT * 0.4)


def test_documented_body_frame_model_reproduces_the_heron_over_20_s():
    """The module docstring's per-substep order, re-implemented in the body frame (slew, lag,
    Fossen forces, ν⁺ = Rot(−r h)(ν + h f/m)), tracks the simulator with random actions."""
    yaw, k, current = 0.3, 2.0, np.array([0.28, 0.28])
    heron = Heron(OPEN_WATER, (0.0, 0.0, yaw), damping_scale=k, current=tuple(current))
    nu, command, thrust = np.zeros(3), np.zeros(2), np.zeros(2)
    alpha = lag_gain(HERON.thrust_lag)
    actions = np.random.default_rng(0).uniform(-1, 1, (240, 2))
    worst = 0.0
    for action in actions:
        heron.step(*action)
        for _ in range(5):
            command += np.clip(action - command, -HERON.slew_per_substep, HERON.slew_per_substep)
            thrust += alpha * (np.interp(command, HERON.thrust_cmd, HERON.thrust_newton) - thrust)
            c, s = math.cos(yaw), math.sin(yaw)
            current_body = np.array([c * current[0] + s * current[1],
                                     -s * current[0] + c * current[1]])
            yaw += nu[2] * SUBSTEP_DT
            nu = heron_substep_reference(nu, thrust, current_body, k)
        worst = max(worst, np.abs(nu - heron.body_velocity).max())
    assert worst < 1e-6
    assert np.abs(nu).max() > 0.3  # it did move


def test_rotating_frame_reproduces_the_coriolis_terms():
    """With no forces, pymunk keeps the world velocity: in the body frame that is u̇ = r v,
    v̇ = −r u (Fossen's Coriolis terms for m11 = m22 = m), to first order in h."""
    heron = Heron(OPEN_WATER, (0.0, 0.0, 0.0))
    heron.body.velocity, heron.body.angular_velocity = (1.0, 0.5), 0.6
    u, v, r = heron.body_velocity
    heron.space.step(SUBSTEP_DT)
    du, dv = np.subtract(heron.body_velocity[:2], (u, v)) / SUBSTEP_DT
    assert du == pytest.approx(r * v, rel=0.02)
    assert dv == pytest.approx(-r * u, rel=0.02)


@pytest.mark.parametrize(
    ("command", "damping_scale", "speed"),
    [(0.40, 1.0, 0.984), (0.40, 2.0, 0.529), (0.57, 2.0, 1.0), (1.0, 1.0, 2.74)],
)
def test_heron_steady_forward_speed(command, damping_scale, speed):
    heron = Heron(OPEN_WATER, (0.0, 0.0, 1.0), damping_scale=damping_scale)
    run(heron, (command, command), 15.0)
    u, v, r = heron.body_velocity
    assert u == pytest.approx(speed, abs=0.01)
    assert abs(v) < 1e-9 and abs(r) < 1e-9
    assert heron.pose[2] == pytest.approx(1.0)


def test_heron_damping_x2_slows_it_down():
    speeds = []
    for k in (1.0, 2.0):
        heron = Heron(OPEN_WATER, (0.0, 0.0, 0.0), damping_scale=k)
        run(heron, (0.4, 0.4), 15.0)
        speeds.append(heron.body_velocity[0])
    assert speeds[1] < 0.6 * speeds[0]


def test_heron_drifts_with_the_current_at_zero_thrust():
    direction = 2.2
    current = (0.4 * math.cos(direction), 0.4 * math.sin(direction))
    heron = Heron(OPEN_WATER, (0.0, 0.0, -0.5), current=current)
    run(heron, (0.0, 0.0), 20.0)
    np.testing.assert_allclose(heron.body.velocity, current, atol=0.005)
    start = np.zeros(2)
    moved = np.array(heron.pose[:2]) - start
    assert math.atan2(moved[1], moved[0]) == pytest.approx(direction, abs=0.05)


def test_heron_differential_thrust_turns_left_and_slips():
    heron = Heron(OPEN_WATER, (0.0, 0.0, 0.0))
    run(heron, (0.2, 1.0), 5.0)  # right thruster stronger: counter-clockwise turn
    u, v, r = heron.body_velocity
    assert r > 0.3 and u > 0.3
    assert v < -0.1  # the hull slips outwards in the turn


def test_husky_tracks_its_twist_with_no_lateral_velocity():
    husky = Husky(OPEN_WATER, (0.0, 0.0, 0.3))
    run(husky, (1.0, 0.5), 0.5)
    u, v, r = husky.body_velocity
    assert u == pytest.approx(HUSKY.max_speed, rel=0.06)  # within ~0.5 s
    assert r == pytest.approx(0.5 * HUSKY.max_yaw_rate, rel=0.06)
    for _ in range(30):
        husky.step(1.0, 0.5)
        assert abs(husky.body_velocity[1]) < 1e-9
    assert husky.body_velocity[0] == pytest.approx(HUSKY.max_speed, rel=1e-3)


def test_husky_velocity_is_its_lagged_twist_under_random_actions():
    husky = Husky(OPEN_WATER, (0.0, 0.0, 0.0))
    for action in np.random.default_rng(1).uniform(-1, 1, (120, 2)):
        husky.step(*action)
        u, v, r = husky.body_velocity
        np.testing.assert_allclose((u, v, r), (husky.twist[0], 0.0, husky.twist[1]), atol=1e-9)


def test_husky_command_slew_and_lag():
    husky = Husky(OPEN_WATER, (0.0, 0.0, 0.0))
    husky._actuate(1.0, -1.0)
    h = SUBSTEP_DT
    assert husky.command == pytest.approx([HUSKY.max_accel[0] * h, -HUSKY.max_accel[1] * h])
    alpha = lag_gain(HUSKY.lag)
    assert husky.twist == pytest.approx([alpha * 3.0 * h, -alpha * 6.0 * h])


def test_husky_damping_scale_slows_its_response():
    speeds = []
    for k in (1.0, 3.0):
        husky = Husky(OPEN_WATER, (0.0, 0.0, 0.0), damping_scale=k)
        run(husky, (1.0, 0.0), 0.5)
        speeds.append(husky.body_velocity[0])
    assert speeds[1] < speeds[0] - 0.1


def corners(robot, size: tuple[float, float]) -> np.ndarray:
    """The four corners (4, 2) of the robot's box, world frame."""
    half = np.array(size) / 2
    local = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * half
    x, y, yaw = robot.pose
    rotation = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    return np.array([x, y]) + local @ rotation.T


@pytest.mark.parametrize("name", ["heron", "husky"])
@pytest.mark.parametrize("heading", [0.0, 0.6])  # head-on and at an angle
def test_robot_driven_at_the_shore_does_not_cross_it(name, heading):
    radius = 30.0
    shore = circle_segments(radius, n=190)  # ~1 m segments, like a lake
    lake_polygon = shore[:, 0]
    lake = Lake(lake_polygon, 0.5 * lake_polygon, "circle")
    robot = make_robot(name, shore, (radius - 8.0, 0.0, heading))
    params = HERON if name == "heron" else HUSKY
    collisions = run(robot, (1.0, 1.0) if name == "heron" else (1.0, 0.0), 10.0)
    assert any(collisions)
    assert collisions[-1]  # still pressed against the shore at the end
    box = corners(robot, (params.length, params.width))
    overlap = np.where(lake.contains(box), 0.0, distance_to_segments(box, shore))
    assert overlap.max() < 0.02  # at most the contact slop inside the land
    assert np.hypot(*robot.pose[:2]) < radius
    position = np.array(robot.pose[:2])
    outwards = np.dot(robot.body.velocity, position / np.linalg.norm(position))
    assert abs(outwards) < 0.05  # the contact stopped the motion into the shore


def test_make_robot_rejects_unknown_robot():
    with pytest.raises(ValueError, match="robot"):
        make_robot("boat", OPEN_WATER, (0.0, 0.0, 0.0))


def test_pose_yaw_is_wrapped():
    husky = Husky(OPEN_WATER, (0.0, 0.0, 3.0))
    run(husky, (0.0, 1.0), 2.0)
    assert -math.pi < husky.pose[2] <= math.pi
    assert husky.body.angle > math.pi


@pytest.mark.parametrize("name", ["heron", "husky"])
def test_the_mirrored_action_drives_the_mirror_image_of_the_motion(name):
    """What ``physdreamer.runs.replay.mirror_slices`` relies on: each robot is symmetric about
    its forward axis, so the mirrored actions drive ``(u, −v, −r)`` of the original motion."""
    actions = held_actions(1)
    mirrored = np.stack(ROBOT_CLASSES[name].mirrored_action(actions[..., 0], actions[..., 1]), -1)
    motion = simulate([make_robot(name, OPEN_WATER, (0.0, 0.0, 0.0))], actions)
    image = simulate([make_robot(name, OPEN_WATER, (0.0, 0.0, 0.0))], mirrored)
    assert np.abs(motion[..., 2]).max() > 0.3  # it turns, so the test can tell the sides apart
    np.testing.assert_allclose(image, motion * np.array([1.0, -1.0, -1.0]), atol=1e-9)
