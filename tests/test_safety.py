"""The safety layer: the step box (position, velocity, acceleration, braking), braking-curve
targets, the clearance monitor, and the controller's guarantees under faults."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import REST_HANDS, hand_frame
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qp_bimanual.controller import ControllerConfig, SharedController
from qp_bimanual.geometry import quat_to_matrix
from qp_bimanual.hands import SIDES, HandFrame, Side
from qp_bimanual.retargeting import MimicryRetargeter, RetargetConfig
from qp_bimanual.safety import CLEARANCE_TOLERANCE, ClearanceMonitor
from qp_bimanual.tasks import SelfCollisionAvoidance, StepBounds, braking_step, braking_target

DT = 0.01  # [s]


def _reference_box(q, step_prev, q_min, q_max, v_max, a_max, dt):
    """StepBounds written out joint by joint, the slow obvious way."""
    lo, hi = [], []
    for j in range(len(q)):
        a = a_max[j] * dt * dt
        brake_up = max(0.0, math.sqrt(2 * a * max(q_max[j] - q[j], 0.0)) - a / 2)
        brake_down = max(0.0, math.sqrt(2 * a * max(q[j] - q_min[j], 0.0)) - a / 2)
        lo.append(max(q_min[j] - q[j], -v_max[j] * dt, step_prev[j] - a, -brake_down))
        hi.append(min(q_max[j] - q[j], v_max[j] * dt, step_prev[j] + a, brake_up))
    return np.array(lo), np.array(hi)


def test_step_box_matches_the_joint_by_joint_reference_and_is_never_empty() -> None:
    """Random walks that take random steps inside the box (the extreme ends included)
    meet the reference box on every tick, never find it empty, and so never leave the
    position limits, exceed v_max or change their step by more than a_max·dt²."""
    rng = np.random.default_rng(0)
    n = 7
    q_min, q_max = -rng.uniform(0.5, 2.0, n), rng.uniform(0.5, 2.0, n)
    v_max, a_max = rng.uniform(1.0, 3.0, n), rng.uniform(5.0, 30.0, n)
    box = StepBounds(q_min, q_max, v_max, a_max, DT)
    for _ in range(20):
        q, step = rng.uniform(q_min, q_max), np.zeros(n)
        for _ in range(400):
            lo, hi = box(q, step)
            ref_lo, ref_hi = _reference_box(q, step, q_min, q_max, v_max, a_max, DT)
            np.testing.assert_allclose(lo, ref_lo, atol=1e-12)
            np.testing.assert_allclose(hi, ref_hi, atol=1e-12)
            assert np.all(lo <= hi + 1e-12)
            choice = rng.random(n)
            new = np.where(choice < 0.3, lo, np.where(choice < 0.6, hi, rng.uniform(lo, hi)))
            assert np.all(np.abs(new - step) <= a_max * DT * DT + 1e-12)
            q, step = q + new, new
            assert np.all(q >= q_min - 1e-12) and np.all(q <= q_max + 1e-12)


def test_braking_bound_stops_a_joint_at_its_limit() -> None:
    """A joint pushed at full speed towards its limit, always taking the largest step the
    box allows, stops at the limit without ever overshooting or braking harder than
    a_max (the braking bound is recursively feasible)."""
    a_max, v_max = np.array([20.0]), np.array([2.5])
    box = StepBounds(np.array([-1.0]), np.array([1.0]), v_max, a_max, DT)
    q, step = np.array([-1.0]), np.zeros(1)
    for _ in range(300):
        lo, hi = box(q, step)
        assert lo[0] <= hi[0] + 1e-12
        new = hi
        assert abs(new[0] - step[0]) <= a_max[0] * DT * DT + 1e-12
        q, step = q + new, new
        assert q[0] <= 1.0 + 1e-12
    assert q[0] > 1.0 - 1e-3 and abs(step[0]) < 1e-9  # it got there and stopped
    assert float(braking_step(np.array(0.0), np.array(1e-3))) == 0.0


def _pose(p, angle=0.0):
    T = np.eye(4)
    c, s = math.cos(angle), math.sin(angle)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = p
    return T


def test_braking_target_follows_a_reachable_goal_exactly_and_brakes_on_a_far_one() -> None:
    """A small error is closed at once (the target is the goal); a large one moves the
    target only along the braking curve, in the error's direction."""
    a_lin, a_ang = 3.0 * DT**2, 10.0 * DT**2
    ee = _pose([0.3, 0.0, 1.0])
    near = _pose([0.3 + 0.4 * a_lin, 0.0, 1.0], 0.4 * a_ang)
    np.testing.assert_allclose(braking_target(ee, near, near, a_lin, a_ang), near, atol=1e-12)
    far = _pose([0.4, 0.0, 1.0], 0.5)
    target = braking_target(ee, far, far, a_lin, a_ang)
    step = target[:3, 3] - ee[:3, 3]
    expected = math.sqrt(2 * a_lin * 0.1) - a_lin / 2
    np.testing.assert_allclose(step, [expected, 0.0, 0.0], atol=1e-12)
    angle = math.atan2(target[1, 0], target[0, 0])
    assert 0.0 < angle == pytest.approx(math.sqrt(2 * a_ang * 0.5) - a_ang / 2, abs=1e-9)
    # a goal in motion: its own motion is followed on top of the braking step
    moved = _pose([0.4 + 0.01, 0.0, 1.0], 0.5)
    target2 = braking_target(ee, moved, far, a_lin, a_ang)
    np.testing.assert_allclose(target2[:3, 3] - target[:3, 3], [0.01, 0.0, 0.0], atol=1e-12)


def test_a_goal_step_is_reached_without_overshoot_or_chatter(default_robot) -> None:
    """A 3 cm goal step (below the jump guard) is reached within 0.5 s, overshoots it
    by under 1 mm, never exceeds a_max, and leaves the arm at rest (no bang-bang)."""
    controller = SharedController(default_robot, ControllerConfig(self_collision=False))
    for k in range(20):
        controller.step(hand_frame(k * DT, REST_HANDS))
    start = controller.T_world_ee[Side.LEFT, :3, 3].copy()
    hands = REST_HANDS.copy()
    hands[Side.LEFT, 0] += 0.03
    errors, steps = [], [controller.dq_step.copy()]
    for k in range(20, 120):
        command = controller.step(hand_frame(k * DT, hands))
        errors.append(command.T_world_ee[Side.LEFT, :3, 3] - start)
        steps.append(controller.dq_step.copy())
    progress = np.array(errors)[:, 0]
    assert progress.max() < 0.03 + 1e-3
    assert abs(progress[50] - 0.03) < 5e-4  # there within 0.5 s
    accel = np.abs(np.diff(np.array(steps), axis=0)) / DT**2
    assert np.all(accel <= default_robot.a_max + 1e-6)
    assert np.abs(steps[-1]).max() < 1e-5


def test_a_failed_solve_decelerates_within_the_acceleration_limit(default_robot) -> None:
    """When the QP fails (a hold), the command decelerates at most by a_max·dt² per tick
    instead of stopping dead, and the arm comes to rest."""
    controller = SharedController(default_robot, ControllerConfig(self_collision=False))
    for k in range(60):
        moving = REST_HANDS + np.array([0.15 * math.sin(0.08 * k), 0.0, 0.0])
        controller.step(hand_frame(k * DT, moving))
    assert np.abs(controller.dq_step).max() > 0.005  # moving briskly

    class Broken:
        def solve(self, task_set, lo=None, hi=None, T_world_ee=None):
            from qp_bimanual.backends.qp import QPResult

            return QPResult(np.full(default_robot.n_joints, np.nan), "ok")

        def reset(self):
            pass

    controller.backend = Broken()
    steps = [controller.dq_step.copy()]
    for k in range(60, 120):
        command = controller.step(hand_frame(k * DT, REST_HANDS))
        assert np.all(np.isfinite(command.q)) and command.diagnostics.qp_status == "hold"
        steps.append(controller.dq_step.copy())
    change = np.abs(np.diff(np.array(steps), axis=0))
    assert np.all(change <= default_robot.a_max * DT * DT + 1e-12)
    assert change.max() > 0.5 * default_robot.a_max.min() * DT * DT  # it did brake
    assert np.abs(steps[-1]).max() == 0.0
    assert controller.stats.non_finite_outputs == 60


def test_clearance_is_exact_and_the_lipschitz_bounds_hold(default_robot) -> None:
    """Over random steps the monitor's distances equal pinocchio's pair-by-pair exact
    distances and the reported clearance is their minimum; and every pair's distance
    changes by no more than its Lipschitz bound Σ_j c_j |Δq_j| (what the collision
    rows' choice of pairs relies on), with steps up to 0.3 rad."""
    import pinocchio as pin

    monitor = ClearanceMonitor(default_robot)
    collision = default_robot.wrapper.collision_model
    geometry_data = pin.GeometryData(collision)
    model = default_robot.wrapper.model
    data = pin.Data(model)
    q_full = np.array(default_robot.wrapper.state.q, dtype=float)
    rng = np.random.default_rng(3)
    q = default_robot.q_ready.copy()
    previous = None
    for k in range(300):
        scale = 0.02 if k % 2 else 0.3
        q_prev = q
        q = np.clip(
            q + rng.normal(0.0, scale, len(q)), default_robot.q_lower, default_robot.q_upper
        )
        reported = monitor.update(q)
        distances = monitor.distances.copy()
        q_full[default_robot.q_index] = q
        pin.forwardKinematics(model, data, q_full)
        pin.updateGeometryPlacements(model, data, collision, geometry_data)
        truth = np.array(
            [
                pin.computeDistance(collision, geometry_data, i).min_distance
                for i in range(len(distances))
            ]
        )
        np.testing.assert_allclose(distances, truth, atol=1e-9)
        assert reported == pytest.approx(truth.min(), abs=1e-9)
        if previous is not None:
            change = np.abs(distances - previous)
            assert np.all(change <= monitor.coefficients @ np.abs(q - q_prev) + 1e-9)
        previous = distances


def test_distance_jacobians_match_finite_differences(default_robot) -> None:
    """∂d/∂q of every pair agrees with central differences (capsule pairs, whose
    distance is analytic, to 1e-5; pairs with a box, whose GJK distance is exact to
    ~1e-6 m, to 1e-2 with a wider step)."""
    monitor = ClearanceMonitor(default_robot)
    geometries = default_robot.wrapper.collision_model.geometryObjects
    rng = np.random.default_rng(1)
    pairs = np.arange(monitor.n_pairs)
    for _ in range(5):
        q = rng.uniform(0.8 * default_robot.q_lower, 0.8 * default_robot.q_upper)
        monitor.update(q)
        distance = monitor.distances.copy()
        J, _ = monitor.distance_jacobians(pairs)
        for j in range(default_robot.n_joints):
            fd = {}
            for h in (1e-6, 2e-4):  # analytic capsule distances; GJK's, exact to ~1e-6 m
                e = np.zeros(len(q))
                e[j] = h
                fd[h] = (monitor.distances_at(q + e) - monitor.distances_at(q - e)) / (2 * h)
            for k, (a, b) in enumerate(monitor._pairs):
                if distance[k] < 1e-3:
                    continue  # in contact: not differentiable
                capsules = all(type(geometries[g].geometry).__name__ == "Capsule" for g in (a, b))
                if capsules:
                    assert abs(fd[1e-6][k] - J[k, j]) < 1e-5, (k, j)
                else:
                    assert abs(fd[2e-4][k] - J[k, j]) < 1e-2, (k, j)
        monitor.update(q)


def test_controller_reports_the_exact_clearance_it_emits(default_robot) -> None:
    """The controller's minimum clearance equals an independent exact measurement of the
    commands it emitted, and stays above margin − tolerance on a close carry; its hand
    slack is the hands' distance less the margin."""
    controller = SharedController(default_robot, ControllerConfig())
    exact = ClearanceMonitor(default_robot)
    collision = default_robot.wrapper.collision_model
    between_hands = [
        i for i, p in enumerate(collision.collisionPairs)
        if {collision.geometryObjects[g].name for g in (p.first, p.second)}
        == {"left_hand_0", "right_hand_0"}
    ]  # fmt: skip
    assert list(controller._hand_pairs) == between_hands
    margin = controller.self_collision.margin
    lowest = math.inf
    for k in range(300):
        squeeze = REST_HANDS.copy()
        gap = 0.13 * (1 - min(k / 150, 1.0))  # hands brought together, then held
        squeeze[Side.LEFT, 1] = gap
        squeeze[Side.RIGHT, 1] = -gap
        command = controller.step(hand_frame(k * DT, squeeze))
        distances = exact.distances_at(command.q)
        lowest = min(lowest, float(distances.min()))
        assert controller.hand_slack() == pytest.approx(
            float(distances[between_hands].min()) - margin, abs=1e-9
        )
    assert lowest >= margin - CLEARANCE_TOLERANCE
    assert controller.stats.min_clearance == pytest.approx(lowest, abs=1e-9)
    assert controller.stats.clearance_violations == 0
    assert lowest < margin + 0.01, lowest  # the carry did press the bodies together


def test_braking_path_is_the_braking_step_repeated(default_robot) -> None:
    """braking_path's ticks are the controller's braking step (the step box's point
    nearest zero) taken again and again from a moving state, ending at rest; and
    certified_to_rest bounds each joint's travel by exactly the path's."""
    from qp_bimanual.safety import braking_path, certified_to_rest

    robot = default_robot
    box = StepBounds(robot.q_lower, robot.q_upper, robot.v_max, robot.a_max, DT)
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(0.5 * robot.q_lower, 0.5 * robot.q_upper)
        step = rng.uniform(-1.0, 1.0, robot.n_joints) * box.v_step
        path = braking_path(q, step, box.a_step, robot.q_lower, robot.q_upper)
        q0, step0 = q.copy(), step.copy()
        reference = []
        while step.any():
            lo, hi = box(q, step)
            step = np.minimum(np.maximum(0.0, lo), hi)
            q = q + step
            reference.append(q)
        assert len(path) == len(reference) > 5
        np.testing.assert_allclose(path, np.array(reference), atol=1e-12)
        # certified_to_rest's travel per joint is the path's: one unit "pair" per joint
        travel = np.abs(path[-1] - q0)
        unit = np.eye(robot.n_joints)
        assert certified_to_rest(travel + 0.01 + 1e-12, unit, step0, box.a_step, 0.01)
        for j in np.flatnonzero(travel > 1e-6):
            short = travel + 0.01 + 1e-12
            short[j] -= 1e-9
            assert not certified_to_rest(short, unit, step0, box.a_step, 0.01)


def test_coordinated_braking_is_a_straight_braking_inside_the_step_box(default_robot) -> None:
    """coordinated_braking_path brakes all joints together along the step, Δq_k =
    Δq (1 − k/T), each joint's step changing by at most a_max·dt² a tick and at rest
    after it; its first step is coordinated_braking_step; the path after one tick of it
    is the path less that tick; and it is admissible exactly when each of its steps lies
    in StepBounds' box at its tick (both answers come up)."""
    from qp_bimanual.safety import coordinated_braking_path, coordinated_braking_step

    robot = default_robot
    box = StepBounds(robot.q_lower, robot.q_upper, robot.v_max, robot.a_max, DT)
    a = box.a_step
    rng = np.random.default_rng(11)
    admissible = []
    for _ in range(200):
        q = rng.uniform(robot.q_lower, robot.q_upper)
        step = rng.uniform(-1.0, 1.0, robot.n_joints) * box.v_step * rng.uniform(0.05, 1.0)
        j = rng.integers(robot.n_joints)  # one joint heading for a limit it is near
        q[j] = (
            robot.q_upper[j] - rng.uniform(0.0, 0.1)
            if step[j] > 0
            else robot.q_lower[j] + rng.uniform(0.0, 0.1)
        )
        path, ok = coordinated_braking_path(q, step, a, robot.q_lower, robot.q_upper)
        span = np.max(np.abs(step) / a)
        steps = np.diff(np.vstack([q, path]), axis=0)
        assert len(path) == math.ceil(span) - 1
        for k, s_k in enumerate(steps, start=1):
            np.testing.assert_allclose(s_k, step * (1.0 - k / span), atol=1e-12)
        changes = np.diff(np.vstack([step, steps, np.zeros(robot.n_joints)]), axis=0)
        assert np.all(np.abs(changes) <= a + 1e-12)
        if len(path):
            np.testing.assert_allclose(coordinated_braking_step(step, a), steps[0], atol=1e-15)
            tail, _ = coordinated_braking_path(path[0], steps[0], a, robot.q_lower, robot.q_upper)
            np.testing.assert_allclose(tail, path[1:], atol=1e-9)
        inside, q_k, s_prev = True, q, step
        for s_k in steps:
            lo, hi = box(q_k, s_prev)
            inside &= bool(np.all(s_k >= lo - 1e-12) and np.all(s_k <= hi + 1e-12))
            q_k, s_prev = q_k + s_k, s_k
        assert ok == inside
        admissible.append(ok)
    assert 20 <= sum(admissible) <= len(admissible) - 20, sum(admissible)


@pytest.mark.parametrize("coordinated", [False, True])
def test_braking_path_check_is_exact_at_every_tick(default_robot, coordinated) -> None:
    """braking_path_clear certifies ticks with the Lipschitz bounds and measures the
    rest, and its answer equals measuring every tick of the path exactly (floors set
    around each path's true minimum, so both answers come up often), for either path
    (an inadmissible coordinated path is never clear)."""
    from qp_bimanual.safety import braking_path, coordinated_braking_path

    robot = default_robot
    monitor, exact = ClearanceMonitor(robot), ClearanceMonitor(robot)
    box = StepBounds(robot.q_lower, robot.q_upper, robot.v_max, robot.a_max, DT)
    rng = np.random.default_rng(8)
    answers = []
    for _ in range(40):
        q = rng.uniform(0.7 * robot.q_lower, 0.7 * robot.q_upper)
        step = rng.uniform(-1.0, 1.0, robot.n_joints) * box.v_step
        if coordinated:
            path, admissible = coordinated_braking_path(
                q, step, box.a_step, robot.q_lower, robot.q_upper
            )
        else:
            path, admissible = braking_path(q, step, box.a_step, robot.q_lower, robot.q_upper), True
        lowest = min(exact.clearance_at(p) for p in path)
        # (the check is asked only of configurations that are clear themselves)
        floor = min(lowest + rng.uniform(-0.02, 0.02), monitor.update(q))
        answer = monitor.braking_path_clear(step, box.a_step, floor, coordinated)
        assert answer == (admissible and lowest >= floor), (lowest, floor, admissible)
        answers.append(answer)
    assert 10 <= sum(answers) <= len(answers) - 10, answers


@pytest.mark.parametrize("coordinated", [False, True])
def test_the_braking_path_check_alone_keeps_the_clearance(default_robot, coordinated) -> None:
    """With the QP's collision rows removed, hands swept through each other at speed
    drive the arms into each other, unless the braking-path check is on: then no tick
    comes below margin − tolerance, by the check alone (the negative control shows the
    motion would collide), with or without the coordinated braking path."""
    lowest = {}
    for check in (False, True):
        config = ControllerConfig(braking_path_check=check, coordinated_braking=coordinated)
        controller = SharedController(default_robot, config)
        task_set = controller.policy._task_set  # the rows out: only the check is left
        task_set.constraints = [
            c for c in task_set.constraints if not isinstance(c, SelfCollisionAvoidance)
        ]
        exact = ClearanceMonitor(default_robot)
        lowest[check] = math.inf
        for k in range(400):
            hands = REST_HANDS.copy()
            sweep = 0.3 * math.sin(2 * math.pi * k * DT / 2.0)  # [m] each hand, ±0.3 m
            hands[Side.LEFT, 1] -= sweep + 0.2
            hands[Side.RIGHT, 1] += sweep + 0.2
            command = controller.step(hand_frame(k * DT, hands))
            lowest[check] = min(lowest[check], exact.clearance_at(command.q))
        if check:
            assert controller.stats.clearance_fallbacks > 0
    floor = controller.self_collision.margin - CLEARANCE_TOLERANCE
    assert lowest[False] < floor - 0.005, lowest  # collides without the check
    assert lowest[True] >= floor, lowest


def test_a_frame_claiming_nan_is_valid_neither_raises_nor_freezes(default_robot) -> None:
    """A HandFrame built with valid=True but NaN or 1e308 values is treated as invalid:
    no exception, finite commands, the goal holds, and tracking resumes afterwards."""
    from qp_bimanual.classifier import ActionClassifier
    from qp_bimanual.classifier.checkpoint import DEFAULT_MODEL

    classifier = ActionClassifier.load(DEFAULT_MODEL)
    controller = SharedController(default_robot, ControllerConfig(), classifier)
    for k in range(50):
        controller.step(hand_frame(k * DT, REST_HANDS))
    goal = controller.retargeter.T_world_goal.copy()
    for k, bad in enumerate((np.nan, 1e308, -1e16, np.inf) * 10):
        position = REST_HANDS.copy()
        position[k % 2] = bad
        frame = HandFrame(
            (50 + k) * DT, position, np.tile([0.0, 0.0, 0.0, 1.0], (2, 1)), np.ones(2, bool)
        )
        command = controller.step(frame)
        assert np.all(np.isfinite(command.q))
        assert command.diagnostics.invalid_hands[k % 2]
    np.testing.assert_allclose(controller.retargeter.T_world_goal, goal, atol=1e-12)
    assert np.all(np.isfinite(classifier._model.h)) and np.all(np.isfinite(classifier._model.c))
    moved = REST_HANDS + np.array([0.02, 0.0, 0.0])
    for k in range(90, 150):
        command = controller.step(hand_frame(k * DT, moved))
    assert command.diagnostics.position_error_m.max() < 1e-3


def test_a_hand_back_after_a_long_dropout_does_not_move_the_goal() -> None:
    """After a 1.5 s dropout a hand that comes back 35 cm away re-latches (a clutch in):
    the goal starts where the end effector is, and the jump guard's speed test never
    spans the dropout."""
    retargeter = MimicryRetargeter(np.eye(3), 1.0, RetargetConfig())
    T_ee = np.tile(np.eye(4), (2, 1, 1))
    retargeter.reset_goals(T_ee)
    retargeter.engage(SIDES)
    quaternion = np.tile([0.0, 0.0, 0.0, 1.0], (2, 1))
    hands = np.array([[0.3, 0.2, 0.0], [0.3, -0.2, 0.0]])
    for k in range(10):
        retargeter.update(HandFrame.from_poses(k * DT, hands, quaternion), T_ee)
    before = retargeter.T_world_goal.copy()
    back = hands + np.array([0.35, 0.0, 0.0])
    out = retargeter.update(HandFrame.from_poses(0.09 + 1.5, back, quaternion), T_ee)
    assert out.relatched.all() and not out.rejected_jump.any()
    np.testing.assert_allclose(out.T_world_goal, before, atol=1e-12)
    # a 35 cm jump 0.05 s after a valid sample is still a jump
    retargeter.update(HandFrame.from_poses(1.60, back, quaternion), T_ee)
    out = retargeter.update(HandFrame.from_poses(1.65, hands, quaternion), T_ee)
    assert out.rejected_jump.all()


def test_witness_point_motion_matches_finite_differences(default_robot) -> None:
    """The witness points' relative motion over a small joint step (what the rows'
    buffer covers) agrees with the motion of those material points."""
    monitor = ClearanceMonitor(default_robot)
    q = default_robot.q_ready.copy()
    monitor.update(q)
    pairs = np.arange(monitor.n_pairs)
    data = monitor._data
    local = []  # each witness point in its body's joint frame
    for k in pairs:
        joint_a, joint_b = monitor._pair_joints[k]
        result = monitor._geometry_data.distanceResults[int(k)]
        local.append(
            (
                joint_a,
                joint_b,
                data.oMi[joint_a].actInv(result.getNearestPoint1()),
                data.oMi[joint_b].actInv(result.getNearestPoint2()),
            )
        )
    step = np.random.default_rng(2).normal(0.0, 1e-6, default_robot.n_joints)
    _, sliding = monitor.distance_jacobians(pairs, step)

    def relative(q: np.ndarray) -> np.ndarray:
        monitor.clearance_at(q)  # forward kinematics at q
        return np.array([data.oMi[b].act(pb) - data.oMi[a].act(pa) for a, b, pa, pb in local])

    moved = np.linalg.norm(relative(q + step) - relative(q), axis=1)
    np.testing.assert_allclose(sliding, moved, rtol=1e-3, atol=1e-12)


def test_adversarial_stream_never_breaks_a_limit(default_robot) -> None:
    """3,000 ticks of the fuzz benchmark's adversarial stream (teleports, NaN and huge
    bursts, frames claiming NaN is valid, frozen and noisy trackers, unreachable reaches,
    clutching, action storms) through shared control: no exception, finite commands,
    position, velocity and acceleration limits on every tick, clearance within the
    tolerance."""
    from qp_bimanual.classifier import ActionClassifier
    from qp_bimanual.classifier.checkpoint import DEFAULT_MODEL
    from qp_bimanual.input.adversarial import AdversarialStream

    controller = SharedController(
        default_robot, ControllerConfig(), ActionClassifier.load(DEFAULT_MODEL)
    )
    exact = ClearanceMonitor(default_robot)
    floor = controller.self_collision.margin - CLEARANCE_TOLERANCE
    q_prev, step_prev = controller.q.copy(), np.zeros(default_robot.n_joints)
    kinds = set()
    for tick in AdversarialStream(seed=7).ticks(3000):
        kinds.add(tick.burst)
        if tick.clutch is not None:
            kind, sides = tick.clutch
            (controller.engage if kind == "engage" else controller.disengage)(sides)
        command = controller.step(tick.frame, tick.t, tick.action)
        q, step = command.q, command.q - q_prev
        assert np.all(np.isfinite(q))
        assert np.all(q >= default_robot.q_lower - 1e-9) and np.all(
            q <= default_robot.q_upper + 1e-9
        )
        assert np.all(np.abs(step) <= default_robot.v_max * DT + 1e-9)
        assert np.all(np.abs(step - step_prev) <= default_robot.a_max * DT * DT + 1e-9)
        assert exact.clearance_at(q) >= floor
        q_prev, step_prev = q, step
    assert len(kinds) >= 8  # most burst kinds were exercised


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    position=st.lists(finite_or_not, min_size=6, max_size=6),
    quaternion=st.lists(finite_or_not, min_size=8, max_size=8),
    valid=st.lists(st.booleans(), min_size=2, max_size=2),
    dt=st.one_of(st.floats(min_value=-1.0, max_value=1e3), st.just(float("nan"))),
)
def test_any_frame_gives_a_safe_command(shared_controller, position, quaternion, valid, dt):
    """Whatever a frame holds (any floats, any validity claim, any time step), step()
    returns a finite command within the limits and does not raise."""
    controller = shared_controller
    q_prev, step_prev = controller.q.copy(), controller.dq_step.copy()
    t = controller.tick * DT + (dt if math.isfinite(dt) else 0.0)
    frame = HandFrame(
        t if math.isfinite(dt) else float("nan"),
        np.array(position).reshape(2, 3),
        np.array(quaternion).reshape(2, 4),
        np.array(valid),
    )
    command = controller.step(frame)
    robot = controller.robot
    assert np.all(np.isfinite(command.q))
    assert np.all(command.q >= robot.q_lower - 1e-9) and np.all(command.q <= robot.q_upper + 1e-9)
    assert np.all(np.abs(command.q - q_prev) <= robot.v_max * DT + 1e-9)
    assert np.all(np.abs(command.q - q_prev - step_prev) <= robot.a_max * DT * DT + 1e-9)


@pytest.fixture(scope="module")
def shared_controller():
    """Shared control on a robot model of its own (its examples run in sequence)."""
    from qp_bimanual.classifier import ActionClassifier
    from qp_bimanual.classifier.checkpoint import DEFAULT_MODEL
    from qp_bimanual.robot import load_robot

    controller = SharedController(
        load_robot("qpb-torso"), ControllerConfig(), ActionClassifier.load(DEFAULT_MODEL)
    )
    for k in range(20):
        controller.step(hand_frame(k * DT, REST_HANDS))
    return controller


def _random_rows(rng: np.random.Generator, k: int = 6, n: int = 15) -> tuple:
    """Random inputs of SelfCollisionAvoidance.approach_bounds: distances across the
    margin, distance Jacobians, a step box around a previous step, sliding, Lipschitz
    rows."""
    distance = rng.uniform(0.0, 0.06, k)
    J_distance = rng.normal(0.0, 0.3, (k, n))
    step = rng.normal(0.0, 0.02, n)
    lo, hi = step - 0.0025, step + 0.0025
    sliding = rng.uniform(0.0, 0.01, k)
    return distance, J_distance, np.full(n, 25.0), lo, hi, DT, sliding, rng.uniform(0, 0.5, (k, n))


def test_each_collision_row_admits_the_step_that_separates_its_pair_fastest() -> None:
    """A row is never infeasible with the box alone: the box step that separates its
    pair fastest satisfies it; inside the buffered margin a row demands separation
    unless even that step approaches."""
    spec = SelfCollisionAvoidance("self_collision")
    rng = np.random.default_rng(5)
    demanded = 0
    for _ in range(200):
        distance, J, a_max, lo, hi, dt, sliding, L = args = _random_rows(rng)
        bound = spec.approach_bounds(*args)
        separating = np.where(J > 0.0, hi, lo)  # (k, n): per pair, each joint's best end
        least = -(J * separating).sum(axis=1)  # the approach at that step
        assert np.all(least <= bound)
        inside = distance < spec.margin
        demanded += int(np.sum(inside & (least < 0.0)))
        assert np.all(bound[inside & (least < -1e-6)] < 0.0)  # it must separate
    assert demanded > 50


def test_compiled_kernels_agree_with_their_python_source() -> None:
    """Each numba kernel on the tick's path (the safety layer's, the LSTM step and vote,
    the feature stream, the retargeter's map, the tracking errors, the policy's
    carry-keeping filter and posture fade) gives what its plain-Python source gives
    (the source is what QP_BIMANUAL_NO_JIT=1 runs and what the docstrings state)."""
    from qp_bimanual.backends.qp import _collision_half_spaces, _half_spaces
    from qp_bimanual.classifier.lstm import _lstm_step, _online_tick, _vote_push
    from qp_bimanual.features import FeatureConfig, InvariantFeatureStream, _invariant_step
    from qp_bimanual.geometry import mapped_pose, pose_errors
    from qp_bimanual.policy import _lag, _relative_motion
    from qp_bimanual.safety import (
        braking_path,
        braking_span,
        certified_by_travel,
        certified_to_rest,
        coordinated_braking_path,
        coordinated_braking_step,
        distance_rows,
        first_uncertified,
    )
    from qp_bimanual.tasks import limits

    rng = np.random.default_rng(11)
    spec = SelfCollisionAvoidance("self_collision")
    lstm_shapes = ((20, 6), (20, 5), (20,), (4, 5), (4,))  # W_ih, W_hh, b, W_out, b_out
    lstm_state = (rng.normal(0, 1, 6), rng.normal(0, 1, 5), rng.normal(0, 1, 5))  # x, h, c
    distance, J, a_max, lo, hi, dt, sliding, L = rows = _random_rows(rng)
    n = J.shape[1]
    axis = np.array([0.3, -0.2, 0.5, 0.8]) / np.linalg.norm([0.3, -0.2, 0.5, 0.8])
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = quat_to_matrix(axis), [0.3, 0.1, 0.2]
    box = (-np.ones(n), np.ones(n), np.full(n, 0.03), np.full(n, 0.0025))
    settings = (spec.margin, spec.braking_share)
    support = np.ones((6, n))
    gaps = np.array([0.1, 0.0, 0.02, 1e-8, 0.3, 0.05])  # [m] two pairs in contact
    normals = rng.normal(0.0, 1.0, (6, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    witness = (rng.normal(0.0, 0.3, (6, 2, 3)), gaps, normals)
    calls = [
        (limits._step_box, (rng.normal(0, 1, n), rng.normal(0, 0.02, n), *box)),
        (limits._may_bind, (distance, L, lo, hi, a_max, dt, *settings, np.arange(6))),
        (limits.braking_row_bounds, (*rows, *settings)),
        (limits._braking_target, (np.eye(4), pose, pose, 3e-4, 1e-3)),
        (distance_rows, (rng.normal(0, 1, (6, n)), *witness, np.arange(6), support, support, lo)),
        (_half_spaces, (J, distance, rng.normal(0, 1, n), np.arange(n) + 7, n + 7)),
        (braking_path, (rng.normal(0, 0.5, n), rng.normal(0, 0.02, n), box[3], box[0], box[1])),
        (certified_to_rest, (distance, np.abs(J), lo, box[3][:n], 0.01)),
        (certified_by_travel, (distance, np.abs(J), np.abs(lo), 0.01)),
        (
            coordinated_braking_path,
            (rng.normal(0, 0.5, n), rng.normal(0, 0.02, n), *box[3:], box[0], box[1]),
        ),
        (coordinated_braking_step, (rng.normal(0, 0.02, n), box[3])),
        (braking_span, (rng.normal(0, 0.02, n), box[3])),
        (_lstm_step, (*(rng.normal(0, 0.5, s) for s in lstm_shapes), *lstm_state)),
        (
            first_uncertified,
            (
                distance,
                np.array([-1, 0, 2, -1, 1, 0]),
                lo,
                np.abs(J),
                rng.normal(0, 0.1, (9, n)),
                1,
                0.01,
                np.zeros(n + 7),
                np.arange(n) + 7,
            ),
        ),
        (
            _collision_half_spaces,
            (
                rng.normal(0, 1, (6, n + 6)),
                np.arange(n) + 6,
                witness[0],
                normals,
                gaps,
                np.arange(6),
                support,
                support,
                np.abs(rng.normal(0, 1, (6, n))),
                a_max,
                lo,
                hi,
                dt,
                *settings,
                rng.normal(0, 1, n),
                np.arange(n) + 7,
                n + 7,
            ),
        ),  # fmt: skip
    ]
    # kernels that advance a state in place: results and the arrays they changed
    goals = np.stack([pose, np.eye(4)])
    goals[1, :3, 3] = [0.1, -0.2, 0.3]
    for first in (True, False):
        calls.append(
            (_relative_motion, (goals, pose.copy(), rng.normal(0, 1, (2, 3)), first, dt, 0.1))
        )
    ring, total = rng.uniform(0, 1, (5, 7)), rng.uniform(0, 3, 7)
    times = np.arange(5) * 0.1
    calls.append((_vote_push, (ring, times, total, 8, 5, 0.0, rng.uniform(0, 1, 7), 0.8)))
    ring, times = rng.uniform(0, 1, (9, 7)), np.arange(9) * 0.1
    calls.append((_vote_push, (ring, times, total, 12, 3, 0.45, rng.uniform(0, 1, 7), 1.25)))
    weights = [rng.normal(0, 0.5, s) for s in lstm_shapes]
    scale = (rng.normal(0, 1, 6), rng.uniform(0.5, 2, 6), rng.normal(0, 1, 6))  # mean, std, row
    state = (rng.normal(0, 1, 5), rng.normal(0, 1, 5), ring, times, total, 12, 3, 0.45, 1.25)
    calls.append((_online_tick, (*weights, *scale, *state)))
    poses = np.array([pose, np.eye(4), pose @ pose])
    calls.append((pose_errors, (poses, poses[::-1].copy())))
    calls.append((_lag, (poses[:2].copy(), poses[1:].copy(), 0.01, 0.087)))
    calls.append((mapped_pose, (pose, rng.normal(0, 1, 3), axis, 1.3, pose.T.copy(), np.eye(4))))
    stream = InvariantFeatureStream(FeatureConfig(feature_set="invariant"))
    for k in range(3):  # past the first sample, so the filters run
        pose = (rng.normal(0, 0.3, (2, 3)), rng.normal(0, 1, (2, 4)))
        stream.update_arrays(0.01 * k, pose[0], pose[1] / np.linalg.norm(pose[1], axis=1)[:, None])
    state = (stream._d, stream._settings, stream._state, stream._p_prev, stream._q_prev)
    calls.append((_invariant_step, (0.04, *pose, *state, stream._filters, stream._row)))
    for kernel, args in calls:
        copies = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
        compiled, plain = kernel(*args), kernel.py_func(*copies)
        compiled = (*(compiled if isinstance(compiled, tuple) else (compiled,)), *args)
        plain = (*(plain if isinstance(plain, tuple) else (plain,)), *copies)
        for a, b in zip(compiled, plain):
            if a is not None:
                np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15, err_msg=kernel.__name__)
