"""Assistance policy: from the recognised action and the current goals to the task set
of one tick (SPEC section 6).

Every task exists for the whole run and is updated in place, so the backend compiles
each once and sees the same names every tick; a mode that is off has its weights at
zero. The default (``null``) set is mimicry: each end effector tracks its goal, with
light regularisation and a very light posture pull, under hard joint position and
velocity limits and, where enabled, hard self-collision avoidance.

Modes (each with an enable flag, for the paper's ablations) and what they change:

=================  =====================================================================
action             effect
=================  =====================================================================
fixed_offset       pose tasks fade out; :class:`FixedOffset` (relative pose + proxy) in
*_hand_fixed       :class:`HoldStill` on the static hand's end effector
self_handover      both hands decelerate (:class:`EndEffectorVelocity`, the paper's 1 → 2 over 1 s);
                   goals arbitrated by the CasADi NLP and blended by hand distance
*_hand_seeking     the other hand's pose weights halve (:class:`SeekingPriority`)
=================  =====================================================================

Switching (SPEC 6.5): each mode has a ramp r ∈ [0, 1] that moves toward 1 while its
action is recognised and toward 0 otherwise, at rate 1 / ``switch_time``, and a blend
factor α = 3r² − 2r³ (smoothstep: it starts and ends with zero rate, so a switch puts no
step into the joint velocities). Every weight the mode touches is interpolated with α;
the dominant weights that are latched with zero error (hold, fixed-offset relative
pose) engage fast and release gradually (:func:`~qp_bimanual.tasks.base.blend_weight`).
Latched quantities (fixed-offset
transform, hold pose) are captured at activation from the current end-effector poses,
so a newly engaged task starts with zero error. With ``hold_onset`` set, a recognised
hold then brings its hand back to where it was when the working hand started to move
(:mod:`qp_bimanual.hold_onset`): the recogniser's latency would otherwise let the held
hand follow the operator's sympathetic drift until the hold is recognised.

Confidence gating (:class:`ConfidenceGate`): with a classifier in the loop the policy
also gets the calibrated probability p of the recognised action. A mode engages only
once p ≥ ``engage`` and stays engaged while p ≥ ``release`` (below it: plain mimicry),
and its ramp moves toward the level ℓ(p) = clip((p − release) / (full − release), 0, 1)
instead of 1, so an uncertain recognition only half-applies its mode. A wrong
engagement of a dominant task (a hold on a hand that is in fact moving, a rigid offset
on hands that are not carrying) costs tracking error for as long as it lasts; a missed
one costs only the assistance, the robot then mimics as unassisted. Given actions
(oracle labels, scripted ``action=``) have p = 1.

Keeping a carry (``fixed_offset_keep``): once engaged, the fixed-offset mode stays engaged,
whatever the classifier says, while the operator's hands move relative to each other
slower than 0.1 m/s and 0.5 rad/s (low-passed over 0.1 s, which removes tremor). A
person miming a carry lets their hands drift apart slowly (a closed-loop operator: 6 cm
in 2 s); letting go of the object, passing it over or working on it moves them apart
fast. Without this rule a dip of the classifier's confidence between the legs of a carry
released the mode for a fraction of a second and the object slipped (the trash bin,
docs/study).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import NamedTuple

import numpy as np

from qp_bimanual.actions import ACTION_LABELS, NULL_LABEL
from qp_bimanual.errors import ConfigError
from qp_bimanual.geometry import pose_between, pose_errors
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.hold_onset import HoldOnset, MotionHistory
from qp_bimanual.jit import kernel
from qp_bimanual.robot.loader import LoadedRobot
from qp_bimanual.tasks import (
    Constraint,
    EndEffectorPose,
    EndEffectorVelocity,
    FixedOffset,
    HoldStill,
    JointPositionLimits,
    JointVelocityLimits,
    Posture,
    Regularization,
    SeekingPriority,
    SelfCollisionAvoidance,
    SelfHandoverGoals,
    SelfHandoverSettings,
    TaskSet,
)
from qp_bimanual.tasks.base import PRIORITIES, blend_weight
from qp_bimanual.tasks.handover_arbitration import ArbitrationResult


@dataclass(frozen=True)
class MimicryWeights:
    """Weights of the default task set.

    Attributes:
        position: end-effector position weight  # [cost] / [m]²
        orientation: end-effector orientation weight  # [cost] / [rad]²
        regularization: joint-step weight  # [cost] / [rad]²
        posture: pull toward the ready posture  # [cost] / [rad]²; keep ≤ 1e-4 × position
        posture_fade: (position [m], angle [rad]) lag of the end effectors behind their
            goals at which the posture pull is off; ``None``: never off (for comparison).
            The pull is w_posture · max(0, 1 − max_arms max(e_p / f_p, e_θ / f_θ)).
    """

    position: float = 1.0
    orientation: float = 1.0
    regularization: float = 1e-4
    posture: float = 1e-6
    # Why it fades: against the step regularisation the pull moves the redundant joints
    # by posture / regularization = 1 % of their distance from the ready posture a tick.
    # That is the point while the hands are on their goals; while an arm catches up it
    # competes with the catching up wherever the tracking error has almost no gradient
    # (a stretched arm at its joint limits, the way out a waist turn away from the ready
    # posture). In a recorded fuzz wait (tests/test_late_waits.py) such an arm fell
    # 82 mm behind and took 1.40 s to its goal with the pull, 0.38 s with it faded.
    posture_fade: tuple[float, float] | None = (0.01, math.radians(5.0))  # [m], [rad]

    def __post_init__(self) -> None:
        _check_nonnegative(self, ("position", "orientation", "regularization", "posture"))
        fade = self.posture_fade
        if fade is not None and not (
            isinstance(fade, (tuple, list))
            and len(fade) == 2
            and all(isinstance(f, (int, float)) and math.isfinite(f) and f > 0 for f in fade)
        ):
            raise ConfigError(
                f"MimicryWeights.posture_fade must be None or (position [m], angle [rad]) "
                f"> 0, got {fade!r}"
            )


@dataclass(frozen=True)
class AssistanceFlags:
    """Which assistance modes may engage (all on: the paper's "assisted" condition)."""

    fixed_offset: bool = True
    hold_still: bool = True
    self_handover: bool = True
    seeking: bool = True

    @classmethod
    def none(cls) -> AssistanceFlags:
        """Every mode off: plain mimicry whatever the action ("unassisted")."""
        return cls(False, False, False, False)

    @classmethod
    def only(cls, *families: str) -> AssistanceFlags:
        """Only the named families on (e.g. ``only("fixed_offset")``)."""
        known = {f.name for f in fields(cls)}
        unknown = set(families) - known
        if unknown:
            raise ConfigError(f"unknown assistance modes {sorted(unknown)}; known: {sorted(known)}")
        return cls(**{name: name in families for name in known})


@dataclass(frozen=True)
class ConfidenceGate:
    """When a recognised action may engage its mode (module docstring).

    Attributes:
        engage: p at or above which a mode engages [-].
        release: p below which an engaged mode releases (≤ ``engage``: hysteresis) [-].
        full: p from which the mode's weight is complete (> ``release``) [-].
    ``ConfidenceGate.off()`` (all zero but ``full``) engages on every recognition at
    full weight, as before gating existed.
    """

    engage: float = 0.6
    release: float = 0.5
    full: float = 0.8

    def __post_init__(self) -> None:
        values = (self.release, self.engage, self.full)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            raise ConfigError(f"ConfidenceGate: thresholds must be numbers, got {values}")
        if not (0.0 <= self.release <= self.engage <= 1.0 and self.release < self.full <= 1.0):
            raise ConfigError(
                "ConfidenceGate needs 0 <= release <= engage <= 1 and release < full <= 1, "
                f"got release={self.release}, engage={self.engage}, full={self.full}"
            )

    @classmethod
    def off(cls) -> ConfidenceGate:
        return cls(engage=0.0, release=0.0, full=1e-9)

    def level(self, p: float) -> float:
        """ℓ(p): the fraction of the mode's weight at confidence p."""
        return min(1.0, max(0.0, (p - self.release) / (self.full - self.release)))


@dataclass(frozen=True)
class AssistanceConfig:
    """Parameters of the assistance modes (validated on construction).

    Attributes:
        enabled: per-mode enable flags.
        switch_time: blend time of a mode switch [s] (0: step).
        fixed_offset_priority: ``soft`` (default: the relative pose weighted 1000, which
            held it to 0.1 mm in the carry experiment) or ``hard`` (an equality of the QP
            plus a Gauss–Newton projection: exact to 1e-6 m, ~100 µs more per tick).
        fixed_offset_relative_weight: relative-pose weight when soft  # [cost] / [m]², [rad]²
        fixed_offset_proxy_weight: proxy-frame tracking weight  # [cost] / [m]², [rad]²
        hold_weight: hold-still pose weight  # [cost] / [m]², [rad]²
        seeking_ratio: seeking-hand / other-hand pose weight (SPEC 6.4: 2)
        self_handover: the self-handover mode's settings.
        confidence: when a recognised action may engage its mode.
        fixed_offset_keep: (speed [m/s], angular speed [rad/s]): an engaged
            fixed-offset mode is kept, whatever the classifier says, while the operator's
            hands move relative to each other slower than this (the relative-mapped
            goals, robot units, low-passed over ``KEEP_FILTER_TIME``); letting go of an
            object, passing it or working on it moves them apart faster. None: off.
        hold_onset: when set, a recognised hold's pose is the held hand's at the onset
            of the working hand's movement (:mod:`qp_bimanual.hold_onset`); None
            (default): the pose at activation.
    """

    enabled: AssistanceFlags = field(default_factory=AssistanceFlags)
    switch_time: float = 0.3  # [s]
    fixed_offset_priority: str = "soft"
    fixed_offset_relative_weight: float = 1000.0
    fixed_offset_proxy_weight: float = 1.0
    hold_weight: float = 50.0
    seeking_ratio: float = 2.0
    self_handover: SelfHandoverSettings = field(default_factory=SelfHandoverSettings)
    confidence: ConfidenceGate = field(default_factory=ConfidenceGate)
    fixed_offset_keep: tuple[float, float] | None = (0.1, 0.5)  # [m/s], [rad/s]
    hold_onset: HoldOnset | None = None

    def __post_init__(self) -> None:
        if not (self.hold_onset is None or isinstance(self.hold_onset, HoldOnset)):
            raise ConfigError(
                f"AssistanceConfig.hold_onset must be a HoldOnset or None, got {self.hold_onset!r}"
            )
        keep = self.fixed_offset_keep
        if keep is not None and not (
            len(keep) == 2 and all(isinstance(v, (int, float)) and v > 0.0 for v in keep)
            and all(math.isfinite(v) for v in keep)
        ):  # fmt: skip
            raise ConfigError(
                "AssistanceConfig.fixed_offset_keep must be None or (speed m/s, angular "
                f"speed rad/s), both > 0 and finite, got {keep!r}"
            )
        _check_nonnegative(
            self,
            (
                "switch_time",
                "fixed_offset_relative_weight",
                "fixed_offset_proxy_weight",
                "hold_weight",
            ),
        )
        if self.fixed_offset_priority not in PRIORITIES:
            raise ConfigError(
                f"AssistanceConfig.fixed_offset_priority must be one of {PRIORITIES}, got "
                f"{self.fixed_offset_priority!r}"
            )
        SeekingPriority(Side.LEFT, self.seeking_ratio)  # validates the ratio


@kernel
def _relative_motion(
    T_world_goal: np.ndarray,
    T_rel_prev: np.ndarray,
    velocity: np.ndarray,
    first: bool,
    dt: float,
    a: float,
) -> tuple[bool, float, float]:
    """One tick of the goals' low-passed relative motion, in place: the right-to-left
    pose T_rel = T_world_right⁻¹ T_world_left (into ``T_rel_prev``, (4, 4)), and the
    velocity rows of ``velocity`` (2, 3) moved a share ``a`` toward this tick's
    (T_rel.p − T_prev.p)/dt [m/s] and vee(R_prevᵀ R_rel)/dt [rad/s] (a tick's turn is
    small: its rotation vector ≈ vee). Returns (finite, |v| [m/s], |ω| [rad/s]); a
    non-finite pose changes nothing, and on the ``first`` tick only the pose is kept.
    ``T_world_goal`` (2, 4, 4) is indexed by :class:`Side` (a kernel: LEFT 0, RIGHT 1)."""
    R_rel, p_rel = np.empty((3, 3)), np.empty(3)
    for i in range(3):
        p_rel[i] = 0.0
        for k in range(3):
            p_rel[i] += T_world_goal[1, k, i] * (T_world_goal[0, k, 3] - T_world_goal[1, k, 3])
            R_rel[i, k] = 0.0
            for m in range(3):
                R_rel[i, k] += T_world_goal[1, m, i] * T_world_goal[0, m, k]
    if not (np.all(np.isfinite(R_rel)) and np.all(np.isfinite(p_rel))):
        return False, 0.0, 0.0
    if not first:
        dR = np.zeros((3, 3))  # R_prevᵀ R_rel
        for i in range(3):
            for k in range(3):
                for m in range(3):
                    dR[i, k] += T_rel_prev[m, i] * R_rel[m, k]
        turn = (dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1])
        for i in range(3):
            velocity[0, i] += a * ((p_rel[i] - T_rel_prev[i, 3]) / dt - velocity[0, i])
            velocity[1, i] += a * (0.5 * turn[i] / dt - velocity[1, i])
    for i in range(3):
        T_rel_prev[i, 3] = p_rel[i]
        for k in range(3):
            T_rel_prev[i, k] = R_rel[i, k]
    speed = math.sqrt(velocity[0, 0] ** 2 + velocity[0, 1] ** 2 + velocity[0, 2] ** 2)
    turn_speed = math.sqrt(velocity[1, 0] ** 2 + velocity[1, 1] ** 2 + velocity[1, 2] ** 2)
    return True, speed, turn_speed


def _check_nonnegative(obj: object, names: tuple[str, ...]) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise ConfigError(f"{type(obj).__name__}.{name} must be a number >= 0, got {value!r}")


KEEP_FILTER_TIME = 0.1  # [s] low pass of the hands' relative speed (fixed_offset_keep)

# Mode keys; the blend factors are kept per key.
FIXED_OFFSET, SELF_HANDOVER = "fixed_offset", "self_handover"
HOLD = {Side.LEFT: "hold_left", Side.RIGHT: "hold_right"}
SEEK = {Side.LEFT: "seek_left", Side.RIGHT: "seek_right"}
MODE_KEYS: tuple[str, ...] = (FIXED_OFFSET, *HOLD.values(), SELF_HANDOVER, *SEEK.values())

# action label -> (enable flag, mode key)
_MODE_OF_ACTION: dict[str, tuple[str, str]] = {
    "fixed_offset": ("fixed_offset", FIXED_OFFSET),
    "right_hand_fixed": ("hold_still", HOLD[Side.RIGHT]),
    "left_hand_fixed": ("hold_still", HOLD[Side.LEFT]),
    "self_handover": ("self_handover", SELF_HANDOVER),
    "right_hand_seeking": ("seeking", SEEK[Side.RIGHT]),
    "left_hand_seeking": ("seeking", SEEK[Side.LEFT]),
}
assert set(_MODE_OF_ACTION) | {NULL_LABEL} == set(ACTION_LABELS)


class _HoldReturn(NamedTuple):
    """A hold's target on its way from the pose at activation to the onset pose."""

    T_from: np.ndarray  # (4, 4)
    T_to: np.ndarray  # (4, 4)
    elapsed: float  # [s]
    duration: float  # [s]


@dataclass(frozen=True, slots=True)
class PolicyOutput:
    """What the policy decided this tick.

    Attributes:
        task_set: the task set to solve.
        T_world_goal: (2, 4, 4) the goals actually tracked (arbitrated in self-handover).
        mode: the engaged mode key (``None``: mimicry).
        blend: mode key -> α (only modes with α > 0).
        arbitration: the NLP result when the self-handover arbitration ran, else None.
    """

    task_set: TaskSet
    T_world_goal: np.ndarray
    mode: str | None
    blend: dict[str, float]
    arbitration: ArbitrationResult | None


class AssistancePolicy:
    """Maps (action, goals, end-effector poses, operator hand distance) to a task set."""

    def __init__(
        self,
        robot: LoadedRobot,
        weights: MimicryWeights,
        self_collision: SelfCollisionAvoidance | None,
        config: AssistanceConfig | None = None,
    ) -> None:
        self.weights = weights
        self.config = config = config or AssistanceConfig()
        T_world_ee = np.stack([robot.T_world_ee(side) for side in SIDES])
        self.pose_tasks = {
            side: EndEffectorPose(
                name=f"{side.label}_ee_pose",
                side=side,
                T_world_target=T_world_ee[side].copy(),
                position_weight=weights.position,
                orientation_weight=weights.orientation,
            )
            for side in SIDES
        }
        self.hold_tasks = {
            side: HoldStill(
                name=f"{side.label}_hold_still",
                side=side,
                T_world_target=T_world_ee[side].copy(),
                position_weight=0.0,
                orientation_weight=0.0,
            )
            for side in SIDES
        }
        self.velocity_tasks = {
            side: EndEffectorVelocity(name=f"{side.label}_ee_velocity", side=side, weight=0.0)
            for side in SIDES
        }
        self.fixed_offset = FixedOffset(
            name="fixed_offset",
            priority=config.fixed_offset_priority,
            relative_position_weight=config.fixed_offset_relative_weight,
            relative_orientation_weight=config.fixed_offset_relative_weight,
            proxy_position_weight=config.fixed_offset_proxy_weight,
            proxy_orientation_weight=config.fixed_offset_proxy_weight,
            blend=0.0,
        )
        self.handover = SelfHandoverGoals(config.self_handover)
        self._seeking = {side: SeekingPriority(side, config.seeking_ratio) for side in SIDES}
        constraints: list[Constraint] = [
            JointPositionLimits("joint_position_limits"),
            JointVelocityLimits("joint_velocity_limits"),
        ]
        if self_collision is not None:
            constraints.append(self_collision)
        self.posture = Posture(
            "ready_posture", q_target=robot.q_ready.copy(), weight=weights.posture
        )
        self._task_set = TaskSet(
            tasks=[
                *self.pose_tasks.values(),
                *self.hold_tasks.values(),
                *self.velocity_tasks.values(),
                self.fixed_offset,
                Regularization("regularization", weight=weights.regularization),
                self.posture,
            ],
            constraints=constraints,
        )
        self._ramp: dict[str, float] = dict.fromkeys(MODE_KEYS, 0.0)  # linear in time
        self.blend: dict[str, float] = dict.fromkeys(MODE_KEYS, 0.0)  # smoothstep of it
        self.mode: str | None = None
        self._handover_time = 0.0  # [s] since the self-handover mode engaged
        self._T_rel_goal_prev = np.eye(4)  # right-to-left goal pose, last tick
        self._relative_seen = False  # whether _T_rel_goal_prev holds one yet
        # low-passed relative velocity of the goals: rows linear [m/s], angular [rad/s]
        self._relative_velocity = np.zeros((2, 3))
        self._idle = True  # no mode engaged or fading: the task weights are mimicry's
        self._time = 0.0  # [s] since the start
        onset = config.hold_onset
        self._history = None if onset is None else MotionHistory(onset)
        # per side, while a hold brings its hand back to its pose at the movement onset
        self._hold_return: dict[Side, _HoldReturn | None] = dict.fromkeys(SIDES)

    def _fade_posture(self, T_world_goal: np.ndarray, T_world_ee: np.ndarray) -> None:
        """The posture pull of this tick: off while an end effector lags its pose
        target (``MimicryWeights.posture_fade``)."""
        fade = self.weights.posture_fade
        if fade is None:
            return
        lag = _lag(T_world_ee, T_world_goal, fade[0], fade[1])
        self.posture.weight = self.weights.posture * max(0.0, 1.0 - lag)

    def mode_of(self, action: str) -> str | None:
        """The mode key an action engages under the enable flags (None: mimicry)."""
        if action == NULL_LABEL:
            return None
        try:
            family, key = _MODE_OF_ACTION[action]
        except KeyError:
            raise ConfigError(f"unknown action {action!r}; known: {ACTION_LABELS}") from None
        return key if getattr(self.config.enabled, family) else None

    def _hands_still_relative(self, T_world_goal: np.ndarray, dt: float) -> bool:
        """Update the low-passed relative velocity of the goals (of the right-to-left pose:
        linear [m/s] and angular [rad/s]) and say whether both are below
        ``fixed_offset_keep``."""
        keep = self.config.fixed_offset_keep
        if keep is None or dt <= 0.0:
            return False
        first = not self._relative_seen
        finite, speed, turn_speed = _relative_motion(
            T_world_goal, self._T_rel_goal_prev, self._relative_velocity, first, dt,
            min(1.0, dt / KEEP_FILTER_TIME),
        )  # fmt: skip
        if not finite:
            return False
        self._relative_seen = True
        # the first tick of the mode: no motion seen yet
        return first or (speed < keep[0] and turn_speed < keep[1])

    def _activate(
        self, mode: str, T_world_goal: np.ndarray, T_world_ee: np.ndarray, back_date: bool
    ) -> None:
        """Latch what the newly engaged mode needs (zero error at activation); with
        ``back_date`` a hold is then brought back to the pose at its onset
        (``hold_onset``)."""
        if mode == FIXED_OFFSET:
            self.fixed_offset.latch(T_world_goal, T_world_ee)
            self._relative_seen = False
            self._relative_velocity[:] = 0.0
        elif mode == SELF_HANDOVER:
            self._handover_time = 0.0
            if self._ramp[SELF_HANDOVER] == 0.0:  # a fresh episode: warm start at the goals
                self.handover.activate(T_world_goal[:, :3, 3])
        else:
            for side, key in HOLD.items():
                if mode == key:
                    T_now = T_world_ee[side].copy()
                    self.hold_tasks[side].latch(T_now)  # zero error now; the return follows
                    T_onset = (
                        self._history.pose_at_onset(side, self._time, T_now) if back_date else None
                    )
                    if T_onset is None:
                        self._hold_return[side] = None
                    else:
                        duration = self.config.hold_onset.return_time(T_now, T_onset)
                        self._hold_return[side] = _HoldReturn(T_now, T_onset, 0.0, duration)

    def _advance_hold_return(self, side: Side, dt: float) -> None:
        """Move the hold's target a tick along its smoothstep from the pose at activation
        to the pose at the movement onset."""
        ret = self._hold_return[side]
        elapsed = ret.elapsed + dt
        s = 1.0 if elapsed >= ret.duration else elapsed / ret.duration
        self.hold_tasks[side].T_world_target = pose_between(
            ret.T_from, ret.T_to, s * s * (3.0 - 2.0 * s)
        )
        self._hold_return[side] = None if s >= 1.0 else ret._replace(elapsed=elapsed)

    def step(
        self,
        action: str,
        T_world_goal: np.ndarray,
        T_world_ee: np.ndarray,
        hand_distance: float,
        dt: float,
        confidence: float = 1.0,
        recognised: bool = False,
    ) -> PolicyOutput:
        """The task set of one tick.

        Args:
            action: the recognised action label (SPEC section 2).
            T_world_goal: (2, 4, 4) relative-mapped goals from the retargeter.
            T_world_ee: (2, 4, 4) current end-effector poses.
            hand_distance: operator hand distance d_t in robot units [m].
            dt: tick [s] (advances the blends).
            confidence: the action's calibrated probability p (1: a given action); gates
                the mode and scales its weight (:class:`ConfidenceGate`).
            recognised: the action is a recogniser's (late by its latency: a hold is
                back-dated, ``hold_onset``), not a given one (oracle labels, a script).
        """
        self._time += dt
        onset = self.config.hold_onset
        back_date = onset is not None and (recognised or onset.given_actions)
        if back_date:
            self._history.record(self._time, T_world_goal, T_world_ee)
        mode = self.mode_of(action)
        gate = self.config.confidence
        if mode is not None and confidence < (gate.release if mode == self.mode else gate.engage):
            mode = None  # not sure enough: plain mimicry
        if self.mode == FIXED_OFFSET and self._hands_still_relative(T_world_goal, dt):
            # the object is still held in both hands: a dip of the classifier's confidence
            # (between the legs of a carry) must not let it slip
            mode = FIXED_OFFSET
        if mode is None and self._idle:  # plain mimicry, every mode fully off: targets only
            for side, pose in self.pose_tasks.items():
                pose.T_world_target = T_world_goal[side]
            self._fade_posture(T_world_goal, T_world_ee)
            return PolicyOutput(self._task_set, T_world_goal, None, {}, None)
        if mode != self.mode:
            if mode is not None:
                self._activate(mode, T_world_goal, T_world_ee, back_date)
            self.mode = mode
        switch_time = self.config.switch_time
        rate = dt / switch_time if switch_time > 0 else 1.0
        ramp = self._ramp
        blend = self.blend
        level = gate.level(confidence)
        for key in MODE_KEYS:
            a = ramp[key]
            target = level if key == mode else 0.0
            a = ramp[key] = min(a + rate, target) if a < target else max(a - rate, target)
            blend[key] = a * a * (3.0 - 2.0 * a)  # smoothstep: no velocity step at either end

        arbitration = None
        a_handover = blend[SELF_HANDOVER]
        if a_handover > 0.0:
            g = T_world_goal[:, :3, 3]
            p, arbitration = self.handover.goals(g, hand_distance)
            T_world_goal = T_world_goal.copy()
            T_world_goal[:, :3, 3] = g + a_handover * (p - g)
            if mode == SELF_HANDOVER:
                self._handover_time += dt
        w_velocity = a_handover * self.config.self_handover.velocity_weight(self._handover_time)

        a_fixed = blend[FIXED_OFFSET]
        if a_fixed > 0.0:
            self.fixed_offset.track(T_world_goal)
        self.fixed_offset.blend = a_fixed
        self.fixed_offset.releasing = mode != FIXED_OFFSET

        w = self.weights
        for side in SIDES:
            seeking = self._seeking[side.other]
            scale = (1.0 - a_fixed) * seeking.pose_weight_scale(side, blend[SEEK[side.other]])
            pose = self.pose_tasks[side]
            pose.T_world_target = T_world_goal[side]
            pose.position_weight = w.position * scale
            pose.orientation_weight = w.orientation * scale
            hold = self.hold_tasks[side]
            if self._hold_return[side] is not None:
                if mode == HOLD[side]:
                    self._advance_hold_return(side, dt)
                else:  # released before its hand was back: the hold fades where it is
                    self._hold_return[side] = None
            hold.position_weight = hold.orientation_weight = blend_weight(
                self.config.hold_weight, blend[HOLD[side]], engaging=mode == HOLD[side]
            )
            self.velocity_tasks[side].weight = w_velocity
        self._fade_posture(T_world_goal, T_world_ee)
        # the weights just set are the mimicry ones once every ramp is back at 0
        self._idle = mode is None and not any(ramp.values())
        return PolicyOutput(
            task_set=self._task_set,
            T_world_goal=T_world_goal,
            mode=mode,
            blend={k: v for k, v in blend.items() if v > 0.0},
            arbitration=arbitration,
        )


@kernel
def _lag(T_ee: np.ndarray, T_goal: np.ndarray, position: float, angle: float) -> float:
    """max over the end effectors of max(e_p / ``position``, e_θ / ``angle``): how far
    they lag their goals (2, 4, 4) in units of the posture fade (compiled: NumPy's
    reductions on 2-vectors cost microseconds each)."""
    e_p, e_theta = pose_errors(T_ee, T_goal)
    lag = 0.0
    for i in range(len(e_p)):
        lag = max(lag, e_p[i] / position, e_theta[i] / angle)
    return lag
