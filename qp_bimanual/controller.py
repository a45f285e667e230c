"""The shared controller: one object, one ``step(hand_frame) -> Command`` per tick.

Stages of a tick (each timed, µs): ``retarget`` (hand → goals), ``classify`` (features
and one LSTM step of the online action classifier, when the controller has one and the
caller gives no action), ``policy`` (action and goals → task set, including
``arbitration``, the self-handover NLP, when it runs),
``qp`` (task set → Δq, placo), ``safety`` (verify and enforce limits), and ``tick``
(the whole call). The controller is deterministic for a given input sequence.

Safety contract: every emitted command is finite and satisfies, per joint,

    q_min ≤ q ≤ q_max,   |Δq| ≤ v_max·dt,   |Δq − Δq_prev| ≤ a_max·dt²

(Δq = q − q_prev the commanded step), and never steps towards a position limit faster
than it can stop at a_max (:class:`~qp_bimanual.tasks.StepBounds`). The QP backend
enforces that box as hard bounds; the safety stage *verifies* the solver output, counts
any violation (expected: zero), refuses non-finite output (hold) and enforces the box
anyway, so a solver bug can never reach the robot. A hold or a failed solve therefore
decelerates within a_max instead of stopping dead.

With self-collision avoidance on, the stage also keeps a second invariant: from every
emitted state there is a way to brake to rest that keeps the robot at least
margin − :data:`~qp_bimanual.safety.CLEARANCE_TOLERANCE` clear at every tick: braking
every joint at its limit, or (``coordinated_braking``) all joints together along the
last step. It measures the command exactly over every checked pair
(:class:`~qp_bimanual.safety.ClearanceMonitor`) and checks the braking paths; a command
that fails is replaced by the next step of the braking that cleared the previous
state, whose path is the previous one less a tick, so the invariant holds by induction
from a clear start. The QP's linearised collision rows keep that fallback rare; the
check makes the clearance hold whatever the solver did.

Two braking paths, because the QP's rows judge a straight continuation of the step:
braking every joint at its limit stops the slower joints first, and the path bends
away from the step (near a body it dips by millimetres where the straight line does
not), while braking together decelerates every joint but the one that needs longest to
stop more gently than it could, and so may not be used near a joint limit
(:func:`~qp_bimanual.safety.coordinated_braking_path`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from qp_bimanual.actions import LABEL_INDEX, NULL_LABEL
from qp_bimanual.backends.groove import GrooveBackend, GrooveConfig
from qp_bimanual.backends.qp import PlacoQPBackend
from qp_bimanual.classifier.online import ActionClassifier
from qp_bimanual.command import Command, TickDiagnostics
from qp_bimanual.errors import ConfigError
from qp_bimanual.geometry import pose_errors
from qp_bimanual.guards import MAX_GOAL_NOISE
from qp_bimanual.hands import SIDES, HandFrame, Side
from qp_bimanual.policy import AssistanceConfig, AssistancePolicy, MimicryWeights
from qp_bimanual.retargeting import MimicryRetargeter, RetargetConfig
from qp_bimanual.robot.loader import LoadedRobot
from qp_bimanual.safety import CLEARANCE_TOLERANCE, ClearanceMonitor, coordinated_braking_step
from qp_bimanual.tasks import (
    JointAccelerationLimits,
    JointPositionLimits,
    JointVelocityLimits,
    SelfCollisionAvoidance,
    StepBounds,
)

BACKENDS: tuple[str, ...] = ("qp", "groove")
# Numerical slack when *verifying* the solver output: QP solvers meet bounds to ~1e-9.
LIMIT_TOLERANCE = 1e-7  # [rad]


@dataclass(frozen=True)
class ControllerConfig:
    """Everything that shapes the loop (validated on construction).

    Attributes:
        dt: control tick [s] (100 Hz default, in scenario time).
        weights: task weights of the default (mimicry) task set.
        self_collision: avoid self-collisions; ``None`` = the robot record's default.
        self_collision_margin / self_collision_trigger: [m]; ``None`` = the record's.
        retarget: retargeting settings.
        assistance: the assistance modes (enable flags, weights, switching time).
        auto_engage: engage the ``arms`` at the first valid sample.
        arms: which arms follow their hand (``("right",)``: the single-arm condition,
            the left arm stays at its ready pose).
        backend: the IK backend, ``qp`` (placo, hard limits; default) or ``groove``
            (the RelaxedIK-style groove-loss NLP of :mod:`qp_bimanual.backends.groove`,
            for comparison), with ``groove`` its settings.
        tracking_deceleration: (linear [m/s²], angular [rad/s²]) deceleration the QP's
            pose targets assume when they close an error along a braking curve
            (:func:`~qp_bimanual.tasks.braking_target`), so that acceleration-limited
            joints do not overshoot; about half of what the bundled robots' joints give
            at the hands near their ready postures.
        braking_path_check: emit only commands from which braking stays clear of
            self-collision until rest, else the braking step
            (:meth:`~qp_bimanual.safety.ClearanceMonitor.braking_path_clear`); off,
            only the QP's linearised rows keep pairs apart (for comparison).
        coordinated_braking: a command whose braking path with every joint at its limit
            is not clear is still emitted if braking all joints together along its step
            is (the fallback then follows that path); off, only the former counts (for
            comparison).
        goal_noise: a negative control for experiments [m]: every tick, each engaged
            arm's mimicry goal position is offset by Gaussian noise of this RMS (3-D;
            σ = goal_noise/√3 per axis), independently per tick and arm, before the
            assistance policy; 0 (default) off. ``goal_noise_seed`` seeds it.
    """

    dt: float = 0.01  # [s]
    weights: MimicryWeights = field(default_factory=MimicryWeights)
    self_collision: bool | None = None
    self_collision_margin: float | None = None  # [m]
    self_collision_trigger: float | None = None  # [m]
    retarget: RetargetConfig = field(default_factory=RetargetConfig)
    assistance: AssistanceConfig = field(default_factory=AssistanceConfig)
    auto_engage: bool = True
    arms: tuple[str, ...] = ("left", "right")
    backend: str = "qp"
    groove: GrooveConfig = field(default_factory=GrooveConfig)
    tracking_deceleration: tuple[float, float] = (3.0, 10.0)  # [m/s², rad/s²]
    braking_path_check: bool = True
    coordinated_braking: bool = True
    goal_noise: float = 0.0  # [m] RMS, 3-D
    goal_noise_seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt) and 1e-4 <= self.dt <= 0.1):
            raise ConfigError(f"ControllerConfig.dt must be in [1e-4, 0.1] s, got {self.dt!r}")
        if len(self.tracking_deceleration) != 2 or not all(
            math.isfinite(a) and a > 0 for a in self.tracking_deceleration
        ):
            raise ConfigError(
                "ControllerConfig.tracking_deceleration must be two decelerations > 0 "
                f"(m/s², rad/s²), got {self.tracking_deceleration!r}"
            )
        if not (math.isfinite(self.goal_noise) and 0.0 <= self.goal_noise <= MAX_GOAL_NOISE):
            raise ConfigError(
                f"ControllerConfig.goal_noise must be in [0, {MAX_GOAL_NOISE}] m, "
                f"got {self.goal_noise!r}"
            )
        if self.backend not in BACKENDS:
            raise ConfigError(
                f"ControllerConfig.backend must be one of {BACKENDS}, got {self.backend!r}"
            )
        names = {side.label for side in SIDES}
        if not self.arms or not set(self.arms) <= names or len(set(self.arms)) != len(self.arms):
            raise ConfigError(
                f"ControllerConfig.arms must name distinct arms of {sorted(names)}, "
                f"got {self.arms!r}"
            )

    @property
    def backend_label(self) -> str:
        """``qp`` or ``groove-<solver>-<variant>``."""
        return "qp" if self.backend == "qp" else self.groove.label

    @property
    def arm_sides(self) -> tuple[Side, ...]:
        """The ``arms`` as sides."""
        return tuple(side for side in SIDES if side.label in self.arms)


@dataclass
class LoopStats:
    """Counters over the controller's lifetime."""

    ticks: int = 0
    invalid_samples: int = 0  # ticks whose sample had at least one unusable hand
    qp_failures: int = 0  # ticks whose full QP failed (soft fallback or hold)
    soft_fallbacks: int = 0
    holds: int = 0
    limit_violations: int = 0  # joint-ticks, solver output outside position limits
    velocity_violations: int = 0  # joint-ticks, solver output above v_max·dt
    acceleration_violations: int = 0  # joint-ticks, solver output above a_max·dt² change
    non_finite_outputs: int = 0  # ticks whose solver output was not finite (held)
    clearance_fallbacks: int = 0  # ticks a braking step replaced a command (see step)
    coordinated_brakes: int = 0  # ticks emitted clear only by braking together (see step)
    clearance_violations: int = 0  # ticks emitted below margin − CLEARANCE_TOLERANCE
    min_clearance: float = math.inf  # [m] smallest clearance emitted (exact)
    rejected_jumps: int = 0  # hand samples absorbed as tracker jumps
    relatches: int = 0  # arms re-latched after an invalid stretch (tracking lost)
    arbitration_solves: int = 0  # self-handover NLP solves
    arbitration_failures: int = 0  # ... that failed (the relative goals were used)


class SharedController:
    """Hand frames in, safe joint commands out.

    The controller owns the configuration of ``robot``'s kinematic model (it writes the
    commanded q into it every tick): give each controller its own loaded robot. With a
    ``classifier``, a tick given no action recognises it from the hands (shared control);
    without one, such a tick is ``null`` (plain mimicry).
    """

    def __init__(
        self,
        robot: LoadedRobot,
        config: ControllerConfig | None = None,
        classifier: ActionClassifier | None = None,
    ) -> None:
        self.robot = robot
        self.classifier = classifier
        self.config = config = config or ControllerConfig()
        sc_record = robot.description.self_collision
        use_sc = sc_record.enabled if config.self_collision is None else config.self_collision
        if use_sc and not sc_record.pairs:
            raise ConfigError(
                f"self-collision avoidance requested but robot {robot.name!r} lists no "
                "self_collision.pairs in its record"
            )
        self.self_collision = (
            SelfCollisionAvoidance(
                "self_collision",
                margin=config.self_collision_margin
                if config.self_collision_margin is not None
                else sc_record.margin,
                trigger=config.self_collision_trigger
                if config.self_collision_trigger is not None
                else sc_record.trigger,
            )
            if use_sc
            else None
        )
        scale = config.retarget.motion_scale or robot.description.motion_scale
        self.retargeter = MimicryRetargeter(
            robot.description.R_world_tracking, scale, config.retarget
        )
        self._step_bounds = StepBounds(
            robot.q_lower, robot.q_upper, robot.v_max, robot.a_max, config.dt
        )
        self.clearance = ClearanceMonitor(robot) if self.self_collision is not None else None
        self._a_step = robot.a_max * config.dt**2  # [rad] per tick, per tick
        self._can_brake = False
        self.backend = (
            PlacoQPBackend(robot, config.dt, self.clearance, config.tracking_deceleration)
            if config.backend == "qp"
            else GrooveBackend(robot, config.dt, config.groove)
        )
        self._ee_frames = tuple((side, robot.ee_frame(side)) for side in SIDES)
        self._controlled = np.array([side in config.arm_sides for side in SIDES])
        self._ee_frame_ids = tuple(
            robot.wrapper.model.getFrameId(robot.ee_frame(side)) for side in SIDES
        )
        self._hand_pairs = (
            self.clearance.pairs_between(*self._ee_frame_ids)
            if self.clearance is not None
            else np.zeros(0, dtype=np.int64)
        )
        self.stats = LoopStats()
        self.reset()

    def reset(self, q: np.ndarray | None = None, dq: np.ndarray | None = None) -> None:
        """Back to ``q`` (default: the ready posture) moving at ``dq`` [rad/s] (default:
        at rest; a robot's measured state, within its velocity limits) with the goals at
        the end effectors; the arms engage at the next valid sample if ``auto_engage``,
        else stay clutched."""
        n = self.robot.n_joints
        q0 = self.robot.q_ready if q is None else np.asarray(q, dtype=float)
        if q0.shape != (n,):
            raise ConfigError(f"reset: q must have {n} entries, got {q0.shape}")
        try:
            dq0 = np.zeros(n) if dq is None else np.asarray(dq, dtype=float)
        except (TypeError, ValueError):
            dq0 = np.full(n, math.nan)  # refused below, with the value given
        if dq0.shape != (n,) or not np.all(np.abs(dq0) <= self.robot.v_max * (1.0 + 1e-9)):
            raise ConfigError(
                f"reset: dq must have {n} finite entries within the velocity limits "
                f"v_max [rad/s], got {dq!r}"
            )
        self.q = np.clip(q0, self.robot.q_lower, self.robot.q_upper)
        self.dq_step = dq0 * self.config.dt  # [rad] last commanded step
        self.robot.set_q(self.q)
        if self.clearance is not None:
            self.clearance.reset()
            floor = self.self_collision.margin - CLEARANCE_TOLERANCE
            self._coordinated = False  # which braking path cleared the last state
            # (at rest the braking path is the posture itself)
            self._can_brake = (
                self.config.braking_path_check
                and self.clearance.update(self.q) >= floor
                and (
                    not self.dq_step.any()
                    or self._braking_clear(self.clearance, self.dq_step, floor)
                )
            )
        self.backend.reset()
        self.T_world_ee = self._ee_poses()
        self.retargeter.reset_goals(self.T_world_ee)
        self.policy = AssistancePolicy(
            self.robot, self.config.weights, self.self_collision, self.config.assistance
        )
        self.hand_distance = 0.0  # [m, robot units] last valid operator hand distance
        self.grip = np.zeros(2)  # [0 open .. 1 closed] the gripper commands, row Side
        self.tick = 0
        self._goal_noise = np.random.default_rng([self.config.goal_noise_seed, 0x6E01])
        if self.classifier is not None:
            self.classifier.reset()
        if self.config.auto_engage:
            self.retargeter.engage(self.config.arm_sides)

    def engage(self, sides: tuple[Side, ...] = SIDES) -> None:
        """Engage arms: they start following their hand at the next valid sample."""
        self.retargeter.engage(sides)

    def disengage(self, sides: tuple[Side, ...] = SIDES) -> None:
        """Clutch out: the goals of ``sides`` freeze."""
        self.retargeter.disengage(sides)

    def hand_slack(self) -> float:
        """How much closer the two hands may come at the current configuration before
        they reach the self-collision margin [m] (min over the pairs between the end
        effectors' bodies of distance − margin); ``inf`` without such pairs."""
        if self.clearance is None or not len(self._hand_pairs):
            return math.inf
        self.clearance.update(self.q)  # free when the last command was measured
        gap = float(self.clearance.distances[self._hand_pairs].min())
        return gap - self.self_collision.margin

    def _braking_clear(self, monitor: ClearanceMonitor, step: np.ndarray, floor: float) -> bool:
        """Whether braking from the monitor's last configuration after ``step`` [rad]
        stays ``floor`` [m] clear: each joint at its limit, else (``coordinated_braking``)
        all together along the step. Remembers which, for the fallback."""
        if monitor.braking_path_clear(step, self._a_step, floor):
            self._coordinated = False
            return True
        if self.config.coordinated_braking and monitor.braking_path_clear(
            step, self._a_step, floor, coordinated=True
        ):
            self._coordinated = True
            self.stats.coordinated_brakes += 1
            return True
        return False

    def _ee_poses(self) -> np.ndarray:
        """(2, 4, 4) end-effector poses of the model's current configuration (from the
        clearance check's forward kinematics when it ran at it: cheaper than placo's)."""
        if self.clearance is not None and self.clearance.measured(self.q):
            return self.clearance.frame_poses(self._ee_frame_ids)
        get = self.robot.wrapper.get_T_world_frame
        out = np.empty((2, 4, 4))
        for side, frame in self._ee_frames:
            out[side] = get(frame)
        return out

    def step(self, frame: HandFrame, t: float | None = None, action: str | None = None) -> Command:
        """Run one control tick on ``frame`` and return the command.

        ``t`` is the tick time [s] (default: the sample time ``frame.t``); a loop that
        resamples a source at a fixed rate passes its own tick time. ``action`` is the
        action (SPEC section 2) that selects the assistance mode; ``None``: the
        classifier's decision (``null`` without a classifier).
        """
        clock = time.perf_counter
        t_start = clock()
        robot, dt = self.robot, self.config.dt
        retarget = self.retargeter.update(frame, self.T_world_ee)
        used = retarget.valid
        all_valid = bool(used[0] and used[1])
        if retarget.refused:
            # the frame claimed values valid that no tracker gives: downstream sees them
            # as invalid (the classifier's features, the diagnostics, the recording)
            frame = HandFrame(
                frame.t, frame.position, frame.quaternion, used, frame.label,
                "non-finite or out-of-workspace values marked valid", frame.grip,
            )  # fmt: skip
        if frame.grip is not None:
            # the trigger drives the gripper of a controlled arm with a usable sample; an
            # unknown (NaN) command or a lost hand keeps the gripper as it is, so a
            # tracker dropout never drops a held object
            update = used & self._controlled & np.isfinite(frame.grip)
            self.grip = np.where(update, frame.grip, self.grip)
        if all_valid:
            p = frame.position
            self.hand_distance = self.retargeter.scale * math.dist(p[0].tolist(), p[1].tolist())
        if self.config.goal_noise > 0.0:  # the negative control (the output is a copy)
            sigma = self.config.goal_noise / math.sqrt(3.0)
            noise = self._goal_noise.normal(0.0, sigma, (2, 3))
            retarget.T_world_goal[:, :3, 3] += noise * retarget.engaged[:, None]
        t_retarget = clock()

        confidence = 1.0
        recognised = action is None and self.classifier is not None
        if action is None:
            if self.classifier is None:
                action = NULL_LABEL
            else:
                if retarget.n_rejected or retarget.n_relatched:
                    self.classifier.restart_stream()
                action, voted = self.classifier.update(frame)
                confidence = float(voted[LABEL_INDEX[action]])
        t_classify = clock()

        decision = self.policy.step(
            action, retarget.T_world_goal, self.T_world_ee, self.hand_distance, dt, confidence,
            recognised,
        )  # fmt: skip
        t_policy = clock()

        q_prev, step_prev = self.q, self.dq_step
        step_lower, step_upper = self._step_bounds(q_prev, step_prev)
        result = self.backend.solve(decision.task_set, step_lower, step_upper, self.T_world_ee)
        t_qp = clock()

        # Safety: verify the solver output, count, then enforce (never trust blindly).
        q_out, status, error = result.q, result.status, result.error
        non_finite = not math.isfinite(float(q_out.sum()))
        if non_finite:  # the backends guard this too; the controller does not rely on it
            q_out, status = q_prev, "hold"
            error = f"non-finite solver output ({result.status}); held"
        lower, upper = q_prev + step_lower, q_prev + step_upper
        # ufuncs rather than np.clip: same result, a third of the call overhead
        q_cmd = np.minimum(np.maximum(q_out, lower), upper)
        clamped = q_cmd - q_out
        was_clamped = bool(clamped.any())
        limit_violations = velocity_violations = acceleration_violations = 0
        # (a hold is Δq = 0 by design: its clamp is the deceleration, not a violation)
        if status != "hold" and was_clamped and np.abs(clamped).max() > LIMIT_TOLERANCE:
            step_out = q_out - q_prev
            outside = JointPositionLimits.violation(q_out, robot.q_lower, robot.q_upper)
            too_fast = JointVelocityLimits.violation(step_out, robot.v_max, dt)
            too_sudden = JointAccelerationLimits.violation(step_out, step_prev, robot.a_max, dt)
            limit_violations = int(np.count_nonzero(outside > LIMIT_TOLERANCE))
            velocity_violations = int(np.count_nonzero(too_fast > LIMIT_TOLERANCE))
            acceleration_violations = int(np.count_nonzero(too_sudden > LIMIT_TOLERANCE))
        if status == "ok" and not was_clamped:
            robot.wrapper.update_kinematics()  # the solver already wrote q_cmd into the model
        else:
            robot.set_q(q_cmd)
        stats = self.stats
        clearance = math.inf
        if self.clearance is not None:
            monitor = self.clearance
            clearance = monitor.update(q_cmd)
            floor = self.self_collision.margin - CLEARANCE_TOLERANCE
            # Invariant (self._can_brake): braking from the emitted state (each joint at
            # its limit, or all together: self._coordinated) keeps every tick at least
            # `floor` clear. A command that keeps it is emitted; otherwise the next step
            # of that braking is, whose path is the last path less its first tick.
            check = self.config.braking_path_check
            safe = clearance >= floor and (
                not check or self._braking_clear(monitor, q_cmd - q_prev, floor)
            )
            if not safe:
                if self._can_brake and self._coordinated:
                    q_brake = q_prev + np.minimum(
                        np.maximum(coordinated_braking_step(step_prev, self._a_step), step_lower),
                        step_upper,
                    )  # (inside the box already: the path was admissible)
                else:
                    q_brake = q_prev + np.minimum(np.maximum(0.0, step_lower), step_upper)
                # without the invariant (a start or reset inside the margin, or the
                # check off): the braking step only if it is clearer
                if self._can_brake or monitor.clearance_at(q_brake) > clearance:
                    q_cmd = q_brake
                    robot.set_q(q_cmd)
                    clearance = monitor.update(q_cmd)
                    stats.clearance_fallbacks += 1
                    safe = self._can_brake or (
                        clearance >= floor
                        and check
                        and self._braking_clear(monitor, q_cmd - q_prev, floor)
                    )
            self._can_brake = safe and check
            stats.clearance_violations += clearance < floor
            stats.min_clearance = min(stats.min_clearance, clearance)
        self.q = q_cmd
        self.dq_step = q_cmd - q_prev
        self.T_world_ee = T_ee = self._ee_poses()
        t_safety = clock()

        T_world_goal = decision.T_world_goal
        position_error, orientation_error = pose_errors(T_ee, T_world_goal)
        stats.ticks += 1
        stats.invalid_samples += not all_valid
        stats.qp_failures += int(status != "ok")
        stats.soft_fallbacks += int(status == "soft_fallback")
        stats.holds += int(status == "hold")
        stats.non_finite_outputs += non_finite
        stats.limit_violations += limit_violations
        stats.velocity_violations += velocity_violations
        stats.acceleration_violations += acceleration_violations
        stats.rejected_jumps += retarget.n_rejected
        stats.relatches += retarget.n_relatched
        arbitration = decision.arbitration
        if arbitration is not None:
            stats.arbitration_solves += 1
            stats.arbitration_failures += not arbitration.success
        t_end = clock()
        timing = {
            "retarget": (t_retarget - t_start) * 1e6,
            "classify": (t_classify - t_retarget) * 1e6,
            "policy": (t_policy - t_classify) * 1e6,
            "arbitration": self.policy.handover.last_solve_us if arbitration is not None else 0.0,
            "qp": (t_qp - t_policy) * 1e6,
            "safety": (t_safety - t_qp) * 1e6,
            "tick": (t_end - t_start) * 1e6,
        }
        diagnostics = TickDiagnostics(
            tick=self.tick,
            qp_status=status,
            qp_error=error,
            limit_violations=limit_violations,
            velocity_violations=velocity_violations,
            acceleration_violations=acceleration_violations,
            clearance_m=clearance,
            invalid_hands=~used,
            invalid_reason=frame.invalid_reason,
            rejected_jumps=retarget.rejected_jump,
            timing_us=timing,
            position_error_m=position_error,
            orientation_error_rad=orientation_error,
            action=action,
            confidence=confidence,
            mode=decision.mode,
            mode_blend=decision.blend,
            arbitration_ok=None if arbitration is None else arbitration.success,
        )
        command = Command(
            t=frame.t if t is None else t,
            joint_names=robot.joint_names,
            q=q_cmd.copy(),
            dq=self.dq_step / dt,
            T_world_goal=T_world_goal,
            T_world_ee=T_ee,
            engaged=retarget.engaged,
            hand_frame=frame,
            diagnostics=diagnostics,
            T_world_hand=retarget.T_world_hand,
            grip=self.grip.copy(),
            T_world_proxy=(
                self.policy.fixed_offset.T_world_proxy.copy()
                if "fixed_offset" in decision.blend
                else None
            ),
        )
        self.tick += 1
        return command
