"""The closed-loop simulated operator: a person stepped with the control loop, who
watches the robot and acts on what they see.

A pre-planned trajectory run through the controller's exact inverse mapping cannot fail
and never looks at the robot (the scenarios' scripted operator until issue 14). This
operator is an agent instead. Each control tick it

1. **observes** what a person at the robot's side sees: the robot's end-effector
   positions and the task's object states (:meth:`ClosedLoopOperator.observe`, called by
   the scenario after its rules ran), through a visuomotor delay (a sample reaches
   the person's decisions ``visuomotor_delay_s`` late);
2. **decides** from that, by running the task's *program*: a generator that yields
   :data:`Step` objects and receives whether each succeeded (a reach arrived, a grasp
   held), so it can wait for a grasp to hold before lifting and retry a failed one;
3. **moves** its hands (the sample :meth:`ClosedLoopOperator.frame_at` returns), with the
   gripper trigger of SPEC §9 in each hand.

Motor model (per hand, tracking frame)
--------------------------------------
* **Internal model of the mapping.** The person believes the robot's hand goes to
  p = EE₀ + ô + ŝ·R̂·(H − H₀): the controller's relative mapping perturbed by a
  per-person calibration error (scale ŝ = s(1 + ε), ε in ``scale_error``; R̂ = R
  turned by ``rotation_error_deg`` about a random axis; origin error ô of
  ``origin_error_m``). It does not invert the controller exactly. Where it sees the
  robot's hand at rest at p_seen, it plans a reach as the hand displacement believed to
  carry it to the target, H* = H + R̂ᵀ(p* − p_seen)/ŝ (the scale and rotation errors
  act on the displacement); where the robot's hand is moving (or not seen yet) it aims
  by its belief alone, H* = H₀ + R̂ᵀ(p* − EE₀ − ô)/ŝ + b (b: its adapted bias).
* **Submovements.** A reach is a primary minimum-jerk submovement to H* plus an aiming
  miss proportional to its length (signal-dependent noise, Harris & Wolpert 1998: RMS
  ``aim_error_m`` for a reach of AIM_REFERENCE), at a peak speed drawn from the person model's named
  ranges (:class:`~qp_bimanual.input.GeneratorConfig` ``transition`` / ``reach`` /
  ``carry``, × the person's ``speed_factor``), duration varied by their
  ``timing_variability``. Submovements superpose (Flash & Henis 1991).
* **Intermittent visual correction** (Meyer et al. 1988, the optimised-submovement
  model): when a submovement ends, the person waits one visuomotor delay to see its
  result, waits for the robot's hand to stop (its seen speed below
  ``settle_speed_m_s``), judges its error to the target (with a perception error of RMS
  ``perception_noise_m``) and, if it is beyond the step's tolerance, issues a
  corrective submovement removing ``correction_gain`` of it through the internal model.
  A reach that does not arrive within its timeout fails. After each reach the hand keeps
  ``adaptation_rate`` of its summed corrections as an aiming bias (trial-by-trial
  visuomotor adaptation).
* **Noise and coupling** act whenever the motor model says they do, never keyed on
  labels: tremor and drift (:class:`~qp_bimanual.operators.submovement_operator.PersonNoise`,
  the person model's ranges) on every sample; mirror movement of gain
  ``mirror_coupling`` while one hand works and the other is still
  (:mod:`qp_bimanual.operators.mirror_movement`'s law, computed online).
* **Trigger.** Closing or opening a gripper moves the trigger at a constant rate (full
  travel in ``trigger_time_s``); the hand is still meanwhile.
* **Handover contact.** Where the hands meet, they stop ``contact_distance_m`` apart
  (a person brings their hands together to 0-6 cm), drawn per person.

The program yields :class:`Hold`, :class:`Reach` (robot-world targets, visually
corrected), :class:`Move` (tracking-frame targets, proprioceptive: rest, the hands
meeting), :class:`Carry` (both hands as one rigid object, visually corrected on their
midpoint), :class:`Grip` and :class:`WaitUntil` (a condition on the *seen* object
states). Each step carries the ground-truth action label of the samples it emits
(docs/classifier/labelling.md), so the oracle condition reads the operator's intent.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Callable, Generator, Iterable, Mapping
from dataclasses import asdict, dataclass, field, fields

import numpy as np
from scipy.spatial.transform import Rotation

from qp_bimanual.actions import NULL_LABEL
from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import SIDES, HandFrame, Side
from qp_bimanual.input.trajectory_file import HandTrajectory
from qp_bimanual.operators.mirror_movement import MIRROR_FADE
from qp_bimanual.operators.noise import PersonNoise
from qp_bimanual.operators.person import GeneratorConfig, OperatorStyle, rest_pose
from qp_bimanual.operators.primitives import min_jerk

Range = tuple[float, float]
_MIRROR = np.array([1.0, -1.0, 1.0])  # the sagittal mirror, tracking frame
_SETTLE_WINDOW = 0.1  # [s] the seen speed of the robot's hand is taken over this
_MIN_MOVE_TIME = 0.3  # [s] shortest primary submovement
_STEP_PAUSE = 0.05  # [s] nominal pause after a step (timing-varied)
AIM_REFERENCE = 0.3  # [m] the reach length whose RMS miss is the person's aim_error_m


@dataclass(frozen=True)
class ClosedLoopConfig:
    """Population ranges of the closed-loop person model; each person draws one value
    uniformly from each range (:meth:`ClosedLoopPerson.sample`).

    ==========================  ================  ==========================================
    field                       default           meaning
    ==========================  ================  ==========================================
    visuomotor_delay_s          (0.10, 0.25) s    seeing → acting delay
    scale_error                 (−0.15, 0.15)     relative error of the believed motion scale
    rotation_error_deg          (0, 10) °         believed mapping rotation error (random
                                                  axis)
    origin_error_m              (0, 0.03) m       believed origin error (random direction)
    aim_error_m                 (0.005, 0.015) m  RMS miss of a 0.3 m primary reach (∝ length)
    perception_noise_m          (0.002, 0.005) m  RMS error judging the robot hand's error
    correction_gain             (0.6, 0.95)       share of a seen error a correction removes
    correction_duration_s       (0.25, 0.4) s     corrective submovement duration
    adaptation_rate             (0, 0.3)          share of a reach's corrections kept as bias
    trigger_time_s              (0.15, 0.35) s    trigger travel, open ↔ closed
    contact_distance_m          (0, 0.06) m       hand distance where the hands meet
    settle_speed_m_s            0.05 m/s          the robot's hand counts as stopped below
    ==========================  ================  ==========================================
    """

    visuomotor_delay_s: Range = (0.10, 0.25)
    scale_error: Range = (-0.15, 0.15)
    rotation_error_deg: Range = (0.0, 10.0)
    origin_error_m: Range = (0.0, 0.03)
    aim_error_m: Range = (0.005, 0.015)
    perception_noise_m: Range = (0.002, 0.005)
    correction_gain: Range = (0.6, 0.95)
    correction_duration_s: Range = (0.25, 0.4)
    adaptation_rate: Range = (0.0, 0.3)
    trigger_time_s: Range = (0.15, 0.35)
    contact_distance_m: Range = (0.0, 0.06)
    settle_speed_m_s: float = 0.05

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            lo, hi = _DOCUMENTED[f.name]
            if f.name == "settle_speed_m_s":
                if not (isinstance(value, (int, float)) and lo < value <= hi):
                    raise ConfigError(
                        f"ClosedLoopConfig.{f.name} must be in ({lo:g}, {hi:g}], got {value!r}"
                    )
                continue
            ok = (
                isinstance(value, tuple)
                and len(value) == 2
                and all(isinstance(v, (int, float)) and math.isfinite(v) for v in value)
                and lo <= value[0] <= value[1] <= hi
            )
            if not ok:
                raise ConfigError(
                    f"ClosedLoopConfig.{f.name} must be a range (low, high) with "
                    f"{lo:g} <= low <= high <= {hi:g}, got {value!r}"
                )


# the documented limits of each range (a person outside them is not a person this
# model was written for)
_DOCUMENTED: dict[str, Range] = {
    "visuomotor_delay_s": (0.0, 0.5),
    "scale_error": (-0.5, 0.5),
    "rotation_error_deg": (0.0, 30.0),
    "origin_error_m": (0.0, 0.1),
    "aim_error_m": (0.0, 0.05),
    "perception_noise_m": (0.0, 0.02),
    "correction_gain": (0.1, 1.0),
    "correction_duration_s": (0.1, 1.0),
    "adaptation_rate": (0.0, 1.0),
    "trigger_time_s": (0.05, 1.0),
    "contact_distance_m": (0.0, 0.1),
    "settle_speed_m_s": (0.0, 0.5),
}


@dataclass(frozen=True)
class ClosedLoopPerson:
    """One person's concrete values of :class:`ClosedLoopConfig` (same units);
    ``R_error`` (3, 3) and ``origin_error`` (3,) [m] are the drawn calibration errors."""

    visuomotor_delay_s: float
    scale_error: float
    R_error: np.ndarray
    origin_error: np.ndarray
    aim_error_m: float
    perception_noise_m: float
    correction_gain: float
    correction_duration_s: Range
    adaptation_rate: float
    trigger_time_s: float
    contact_distance_m: float
    settle_speed_m_s: float

    @staticmethod
    def sample(rng: np.random.Generator, config: ClosedLoopConfig) -> ClosedLoopPerson:
        def uniform(r: Range) -> float:
            return float(rng.uniform(r[0], r[1]))

        def direction() -> np.ndarray:
            v = rng.normal(size=3)
            return v / np.linalg.norm(v)

        angle = math.radians(uniform(config.rotation_error_deg))
        return ClosedLoopPerson(
            visuomotor_delay_s=uniform(config.visuomotor_delay_s),
            scale_error=uniform(config.scale_error),
            R_error=Rotation.from_rotvec(angle * direction()).as_matrix(),
            origin_error=uniform(config.origin_error_m) * direction(),
            aim_error_m=uniform(config.aim_error_m),
            perception_noise_m=uniform(config.perception_noise_m),
            correction_gain=uniform(config.correction_gain),
            correction_duration_s=config.correction_duration_s,
            adaptation_rate=uniform(config.adaptation_rate),
            trigger_time_s=uniform(config.trigger_time_s),
            contact_distance_m=uniform(config.contact_distance_m),
            settle_speed_m_s=config.settle_speed_m_s,
        )

    def to_dict(self) -> dict[str, object]:
        """JSON-ready values (the calibration errors as angle [deg] and norm [m])."""
        d = asdict(self)
        d["R_error_deg"] = math.degrees(
            float(np.linalg.norm(Rotation.from_matrix(self.R_error).as_rotvec()))
        )
        d["origin_error_m"] = float(np.linalg.norm(self.origin_error))
        del d["R_error"], d["origin_error"]
        return d


@dataclass(frozen=True)
class MappingBelief:
    """What the person believes the operator → robot mapping is:
    p = EE₀ + ô + ŝ·R̂·(H − H₀) per hand (robot world [m] ← tracking frame [m])."""

    H0: np.ndarray  # (2, 3) [m] the hands where the mapping latched
    p0: np.ndarray  # (2, 3) [m] EE₀ + ô
    R: np.ndarray  # (3, 3) R̂
    scale: float  # ŝ

    def hand_for(self, p_world: np.ndarray, side: Side) -> np.ndarray:
        """Where ``side``'s hand must go for the robot's to reach ``p_world``."""
        return self.H0[side] + self.R.T @ (np.asarray(p_world) - self.p0[side]) / self.scale

    def hand_delta(self, dp_world: np.ndarray) -> np.ndarray:
        """The hand displacement believed to move the robot's hand by ``dp_world``."""
        return self.R.T @ np.asarray(dp_world) / self.scale

    def hand_turn(self, rotvec_world: np.ndarray) -> np.ndarray:
        """The hand rotation (tracking-frame rotation vector) believed to turn the robot's
        hand by the world rotation vector ``rotvec_world``."""
        return self.R.T @ np.asarray(rotvec_world)


# --------------------------------------------------------------------------------------
# Steps of a task program


@dataclass
class Hold:
    """Both hands still for ``duration`` [s]."""

    duration: float
    label: str = NULL_LABEL
    kind: str = "idle"


@dataclass
class Reach:
    """Bring the robot's hands to ``targets`` (side → robot-world position [m]), the
    other hand still, turning each by ``turn`` (side → world rotation vector [rad]);
    done when every target is seen within ``tol`` [m], failed after ``timeout`` [s]."""

    targets: Mapping[Side, np.ndarray]
    label: str = NULL_LABEL
    kind: str = "reach"
    speed: str = "transition"
    tol: float = 0.01
    turn: Mapping[Side, np.ndarray] | None = None
    timeout: float = 6.0
    pause: float = _STEP_PAUSE


@dataclass
class Move:
    """Move the hands to ``targets`` (side → tracking-frame position [m]) by feel, not
    looking at the robot (back to rest, the hands meeting); done when the motion ends."""

    targets: Mapping[Side, np.ndarray]
    label: str = NULL_LABEL
    kind: str = "move"
    speed: str = "transition"
    pause: float = _STEP_PAUSE


@dataclass
class Carry:
    """Both hands move as one rigid object: their robot midpoint to ``target``
    (robot world [m]), turning by ``turn`` (world rotation vector [rad]) about it, at
    carry speed; visually corrected on the midpoint to ``tol`` [m] (None: not looked
    at, done when the motion ends)."""

    target: np.ndarray
    turn: np.ndarray | None = None
    label: str = "fixed_offset"
    kind: str = "carry"
    tol: float | None = None
    timeout: float = 8.0
    pause: float = _STEP_PAUSE


@dataclass
class Grip:
    """Close (``closed=True``) or open the gripper trigger of ``sides``, the hands still."""

    sides: tuple[Side, ...]
    closed: bool
    label: str = NULL_LABEL
    kind: str = "grip"


@dataclass
class WaitUntil:
    """Hands still until ``condition(seen_state)`` holds for the *seen* object states
    (success) or ``timeout`` [s] passes (failure)."""

    condition: Callable[[Mapping[str, object]], bool]
    timeout: float = 1.0
    label: str = NULL_LABEL
    kind: str = "wait"


Step = Hold | Reach | Move | Carry | Grip | WaitUntil
Program = Generator[Step, bool, None]
SPEED_RANGES = ("transition", "reach", "carry")


@dataclass(frozen=True)
class StepRecord:
    """What a step did: its kind, label, start and end [s] and whether it succeeded."""

    kind: str
    label: str
    start: float
    end: float
    ok: bool


@dataclass
class _Submovement:
    t0: float
    duration: float
    dp: np.ndarray  # (3,) [m] at completion
    dr: np.ndarray = field(default_factory=lambda: np.zeros(3))  # rotation vector [rad]
    pivot: np.ndarray | None = None  # rotate the position about this point (rigid carry)
    p_start: np.ndarray | None = None  # the hand's base position when a pivot is used

    def offset(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        s = float(min_jerk((t - self.t0) / self.duration))
        if self.pivot is None:
            return self.dp * s, self.dr * s
        turn = Rotation.from_rotvec(self.dr * s)
        moved = self.pivot + self.dp * s + turn.apply(self.p_start - self.pivot)
        return moved - self.p_start, self.dr * s

    @property
    def end(self) -> float:
        return self.t0 + self.duration


def _as_program(steps: Iterable[Step]) -> Program:
    """A fixed sequence of steps as a program (the results are not looked at)."""
    # not ``yield from``: that would pass the results on to the sequence's iterator
    for step in steps:  # noqa: UP028
        yield step


class ClosedLoopOperator:
    """A simulated person stepped with the control loop (see the module docstring).

    It is the run's hand source (``frame_at``) and is told what it sees after each
    tick (``observe``). ``start(program)`` gives it its task.

    Args:
        style: the person model (speeds, timing, tremor, drift, rest pose, handedness).
        person: the closed-loop part (delay, calibration error, corrections, trigger).
        seed: the random streams (aiming misses, perception, noise).
        T_world_ee0: (2, 4, 4) the robot's end effectors where the mapping latches.
        R_world_tracking: (3, 3) and ``motion_scale``: the controller's mapping, which
            the person believes with their calibration error.
        t_max: the trial's length [s] (the source's end).
        config: the person model's ranges (speeds, workspace = the person's reach).
        mirror_coupling: gain of the still hand's mirror movement (0: a still hand).
    """

    def __init__(
        self,
        style: OperatorStyle,
        person: ClosedLoopPerson,
        seed: int,
        T_world_ee0: np.ndarray,
        R_world_tracking: np.ndarray,
        motion_scale: float,
        t_max: float,
        config: GeneratorConfig | None = None,
        mirror_coupling: float = 0.0,
    ) -> None:
        if not (math.isfinite(mirror_coupling) and 0.0 <= mirror_coupling <= 1.0):
            raise ConfigError(f"mirror_coupling must be in [0, 1], got {mirror_coupling!r}")
        if not (math.isfinite(t_max) and t_max > 0.0):
            raise ConfigError(f"t_max must be a positive number of seconds, got {t_max!r}")
        self.style, self.person, self.seed = style, person, int(seed)
        self.config = config if config is not None else GeneratorConfig()
        self.mirror_coupling = float(mirror_coupling)
        self.t_max = float(t_max)
        self._rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0xC105ED]))
        self._noise = PersonNoise(
            style, self.config, np.random.default_rng(np.random.SeedSequence([self.seed, 1]))
        )
        rest_position, self._rest_quat = rest_pose(style)
        self.rest = rest_position + self._rng.normal(0.0, 0.01, (2, 3))  # (2, 3) [m]
        self.start_position = self.rest.copy()
        T0 = np.asarray(T_world_ee0, dtype=float)
        self.belief = MappingBelief(
            H0=self.start_position.copy(),
            p0=T0[:, :3, 3] + person.origin_error,
            R=person.R_error @ np.asarray(R_world_tracking, dtype=float),
            scale=float(motion_scale) * (1.0 + person.scale_error),
        )
        self._box = (np.asarray(self.config.workspace_min), np.asarray(self.config.workspace_max))
        # motor state (tracking frame)
        self._base = self.start_position.copy()
        self._base_rot = [Rotation.from_quat(q) for q in self._rest_quat]
        self._subs: list[list[_Submovement]] = [[], []]
        self._bias = np.zeros((2, 3))  # [m] adapted aiming bias per hand
        self.grip = np.zeros(2)  # trigger, 0 open .. 1 closed
        self._grip_target = np.zeros(2)
        # what the person has seen: (t, end-effector positions (2, 3), object states)
        self._seen_t: list[float] = []
        self._seen_p: list[np.ndarray] = []
        self._seen_state: list[Mapping[str, object]] = []
        # the program and the step being executed
        self._program: Program | None = None
        self._step: Step | None = None
        self._step_start = 0.0
        self._phase = ""
        self._phase_until = 0.0
        self._corrections = np.zeros((2, 3))
        self._finished_at: float | None = None
        self.log: list[StepRecord] = []
        # mirror movement: the still hand, the working hand's start, the fading offset
        self._mirror_run: tuple[Side, np.ndarray] | None = None
        self._mirror_fades: list[tuple[Side, float, np.ndarray]] = []
        self._t = 0.0
        self._samples: list[tuple[float, np.ndarray, np.ndarray, str, np.ndarray]] = []

    # ---- the hand-source protocol -----------------------------------------------------

    @property
    def start_time(self) -> float:
        return 0.0

    @property
    def end_time(self) -> float:
        return self.t_max

    @property
    def finished(self) -> bool:
        """The program is done and the hands have rested half a second: the run can end."""
        return self._finished_at is not None and self._t >= self._finished_at + 0.5

    def start(self, program: Program | Iterable[Step]) -> None:
        """Give the operator its task: a generator of steps, sent whether each succeeded
        (see the module docstring), or a plain sequence of steps."""
        if not hasattr(program, "send"):
            program = _as_program(program)
        self._program = program

    def frame_at(self, t: float) -> HandFrame:
        """The hands' sample at ``t`` [s] (call once per tick, ``t`` increasing)."""
        if self._program is None:
            raise ConfigError("ClosedLoopOperator: start(program) before the run")
        self._t = t
        if self._step is None and self._finished_at is None:
            self._next(t, True)
        for _ in range(8):  # steps that end at once (a reached trigger) chain in one tick
            if self._step is None or not self._advance(t):
                break
        rate = 1.0 / max(self.person.trigger_time_s, 1e-3)
        dt = t - self._samples[-1][0] if self._samples else 0.0
        self.grip += np.clip(self._grip_target - self.grip, -rate * dt, rate * dt)
        position, rotations = self._nominal(t, fold=True)
        position = position + self._mirror_offset(t, position)
        tremor, tremor_rot = self._noise.evaluate(np.array([t]))
        position = position + tremor[0]
        quaternion = np.stack(
            [(Rotation.from_rotvec(tremor_rot[0, s]) * rotations[s]).as_quat() for s in SIDES]
        )
        label = self._step.label if self._step is not None else NULL_LABEL
        self._samples.append((t, position, quaternion, label, self.grip.copy()))
        return HandFrame.from_poses(t, position, quaternion, label, self.grip.copy())

    def observe(self, t: float, T_world_ee: np.ndarray, state: Mapping[str, object]) -> None:
        """What the robot and the task's objects did at ``t`` [s] (the person sees it one
        visuomotor delay later)."""
        self._seen_t.append(float(t))
        self._seen_p.append(np.array(T_world_ee[:, :3, 3], dtype=float))
        self._seen_state.append(state)
        keep = t - self.person.visuomotor_delay_s - 2.0 * _SETTLE_WINDOW
        cut = bisect_right(self._seen_t, keep) - 1
        if cut > 0:
            del self._seen_t[:cut], self._seen_p[:cut], self._seen_state[:cut]

    def recording(self) -> HandTrajectory:
        """The samples emitted so far, labelled, with the trigger."""
        if not self._samples:
            raise ConfigError("ClosedLoopOperator.recording: no samples yet")
        t, p, q, labels, g = zip(*self._samples)
        return HandTrajectory.from_arrays(
            np.array(t), np.stack(p), np.stack(q), list(labels), grip=np.stack(g)
        )

    def planned_position(self) -> np.ndarray:
        """(2, 3) [m, tracking frame] where the hands will be when their current
        movements end (tremor, drift and mirror movement aside)."""
        return np.stack([self._planned_end(side) for side in SIDES])

    # ---- what the person sees ---------------------------------------------------------

    def _seen_index(self, t: float) -> int | None:
        i = bisect_right(self._seen_t, t - self.person.visuomotor_delay_s) - 1
        return i if i >= 0 else None

    def seen_state(self) -> Mapping[str, object] | None:
        """The object states as the person sees them now (``None`` before any)."""
        i = self._seen_index(self._t)
        return None if i is None else self._seen_state[i]

    def seen_hands(self) -> np.ndarray | None:
        """(2, 3) [m, robot world] the robot's end effectors as the person sees them now
        (``None`` before any)."""
        i = self._seen_index(self._t)
        return None if i is None else self._seen_p[i].copy()

    def _seen_robot(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Seen end-effector positions (2, 3) [m] and speeds (2,) [m/s]."""
        i = self._seen_index(t)
        if i is None:
            return None
        j = bisect_right(self._seen_t, self._seen_t[i] - _SETTLE_WINDOW) - 1
        if j < 0 or j == i:
            return self._seen_p[i], np.full(2, math.inf)
        speed = np.linalg.norm(self._seen_p[i] - self._seen_p[j], axis=1)
        return self._seen_p[i], speed / (self._seen_t[i] - self._seen_t[j])

    # ---- the program ------------------------------------------------------------------

    def _next(self, t: float, ok: bool) -> None:
        if self._step is not None:
            s = self._step
            self.log.append(StepRecord(s.kind, s.label, self._step_start, t, ok))
        try:
            step = self._program.send(ok) if self._step is not None else next(self._program)
        except StopIteration:
            self._step = None
            self._finished_at = t
            self._end_mirror_run(t)
            return
        self._step, self._step_start = step, t
        self._begin(step, t)

    def _speed(self, name: str) -> float:
        if name not in SPEED_RANGES:
            raise ConfigError(f"speed must be one of {SPEED_RANGES}, got {name!r}")
        lo, hi = getattr(self.config, f"{name}_peak_speed")
        centre = math.sqrt(lo * hi) * self.style.speed_factor
        sigma = math.log(hi / lo) / 4.0
        return float(np.clip(centre * math.exp(sigma * self._rng.standard_normal()), lo, hi))

    def _time(self, nominal: float) -> float:
        f = math.exp(self.style.timing_variability * self._rng.standard_normal())
        return nominal * min(max(f, 0.5), 2.0)

    def _clip(self, p: np.ndarray) -> np.ndarray:
        """A hand target inside the person's reach."""
        return np.clip(p, self._box[0], self._box[1])

    def _planned_end(self, side: Side) -> np.ndarray:
        return self._base[side] + sum(
            (sub.offset(sub.end)[0] for sub in self._subs[side]), np.zeros(3)
        )

    def _submove(
        self, side: Side, t: float, target: np.ndarray, speed: float, turn: np.ndarray | None
    ) -> float:
        """A primary submovement of ``side`` to ``target`` (clipped to the reach); returns
        its end [s]."""
        dp = self._clip(target) - self._planned_end(side)
        dr = np.zeros(3) if turn is None else np.asarray(turn, dtype=float)
        duration = max(
            1.875 * float(np.linalg.norm(dp)) / speed,
            1.875 * float(np.linalg.norm(dr)) / 3.0,  # at most 3 rad/s of wrist rotation
            _MIN_MOVE_TIME,
        )
        duration = self._time(duration)
        self._subs[side].append(_Submovement(t, duration, dp, dr))
        return t + duration

    def _begin(self, step: Step, t: float) -> None:
        self._corrections[:] = 0.0
        moving: tuple[Side, ...] = ()
        if isinstance(step, Reach):
            speed, end = self._speed(step.speed), t
            seen = self._seen_robot(t)
            for side, p_world in step.targets.items():
                if seen is not None and seen[1][side] <= self.person.settle_speed_m_s:
                    # relative to where the robot's hand is seen to rest
                    dp_world = np.asarray(p_world) - seen[0][side]
                    aim = self._nominal(t)[0][side] + self.belief.hand_delta(dp_world)
                else:
                    aim = self.belief.hand_for(p_world, side) + self._bias[side]
                length = float(np.linalg.norm(aim - self._planned_end(side)))
                rms = self.person.aim_error_m * length / AIM_REFERENCE
                miss = self._rng.normal(0.0, rms / math.sqrt(3.0), 3)
                turn = None if step.turn is None or side not in step.turn else step.turn[side]
                turn = None if turn is None else self.belief.hand_turn(turn)
                end = max(end, self._submove(side, t, aim + miss, speed, turn))
            self._phase, self._phase_until = "moving", end
            moving = tuple(step.targets)
        elif isinstance(step, Move):
            speed, end = self._speed(step.speed), t
            for side, target in step.targets.items():
                end = max(end, self._submove(side, t, np.asarray(target, float), speed, None))
            self._phase, self._phase_until = "moving", end + self._time(step.pause)
            moving = tuple(step.targets)
        elif isinstance(step, Carry):
            self._carry(step, t, None)
            moving = SIDES
        elif isinstance(step, Grip):
            for side in step.sides:
                self._grip_target[side] = 1.0 if step.closed else 0.0
        elif isinstance(step, Hold):
            self._phase_until = t + self._time(step.duration)
        elif not isinstance(step, WaitUntil):
            raise ConfigError(f"a task program yielded {step!r}, not a step")
        self._mirror_step(t, moving)

    def _carry(self, step: Carry, t: float, correction: np.ndarray | None) -> None:
        """A rigid submovement of both hands about their planned midpoint: the primary
        one to ``step.target`` (``correction`` None) or a corrective translation."""
        mid_end = 0.5 * (self._planned_end(Side.LEFT) + self._planned_end(Side.RIGHT))
        if correction is None:
            seen = self._seen_robot(t)
            if seen is not None and np.all(seen[1] <= self.person.settle_speed_m_s):
                # relative to where the robot's hands are seen to rest
                dp_world = np.asarray(step.target) - seen[0].mean(axis=0)
                aim = self._nominal(t)[0].mean(axis=0) + self.belief.hand_delta(dp_world)
            else:
                beliefs = [self.belief.hand_for(step.target, s) + self._bias[s] for s in SIDES]
                aim = np.mean(beliefs, axis=0)
            dc = self._clip(aim) - mid_end
            dr = np.zeros(3) if step.turn is None else self.belief.hand_turn(step.turn)
            speed = self._speed("carry")
            duration = max(1.875 * float(np.linalg.norm(dc)) / speed, 0.6)
        else:
            dc, dr = correction, np.zeros(3)
            duration = float(self._rng.uniform(*self.person.correction_duration_s))
        duration = self._time(duration)
        for side in SIDES:
            start = self._planned_end(side)
            self._subs[side].append(_Submovement(t, duration, dc, dr, mid_end, start))
        self._phase, self._phase_until = "moving", t + duration

    def _advance(self, t: float) -> bool:
        """Run the current step at ``t``; True when it ended (the next one began)."""
        step = self._step
        elapsed = t - self._step_start
        if isinstance(step, Hold):
            return self._end_if(t >= self._phase_until, t, True)
        if isinstance(step, Move):
            return self._end_if(t >= self._phase_until, t, True)
        if isinstance(step, Grip):
            done = all(abs(self.grip[s] - self._grip_target[s]) < 1e-9 for s in step.sides)
            return self._end_if(done, t, True)
        if isinstance(step, WaitUntil):
            state = self.seen_state()
            if state is not None and step.condition(state):
                return self._end_if(True, t, True)
            return self._end_if(elapsed >= step.timeout, t, False)
        if isinstance(step, (Reach, Carry)):
            if elapsed >= step.timeout:
                return self._end_if(True, t, False)
            if self._phase == "moving":
                if t >= self._phase_until:
                    self._phase, self._phase_until = "looking", t + self.person.visuomotor_delay_s
                return False
            if self._phase == "pausing":
                return self._end_if(t >= self._phase_until, t, True)
            if t < self._phase_until:
                return False
            return self._look(step, t)
        raise AssertionError(step)  # pragma: no cover

    def _end_if(self, done: bool, t: float, ok: bool) -> bool:
        if done:
            self._next(t, ok)
        return done

    def _look(self, step: Reach | Carry, t: float) -> bool:
        """Judge the seen result of the last submovement; correct, or finish the step."""
        if isinstance(step, Carry) and step.tol is None:
            return self._finish_reach(step, t)
        seen = self._seen_robot(t)
        if seen is None:
            return False
        p_seen, speed = seen
        sides = tuple(step.targets) if isinstance(step, Reach) else SIDES
        if np.any(speed[list(sides)] > self.person.settle_speed_m_s):
            return False  # the robot's hand is still moving: wait for it to stop
        sigma = self.person.perception_noise_m / math.sqrt(3.0)
        if isinstance(step, Reach):
            errors = {
                s: np.asarray(step.targets[s]) - p_seen[s] + self._rng.normal(0.0, sigma, 3)
                for s in sides
            }
            late = {s: e for s, e in errors.items() if np.linalg.norm(e) > step.tol}
            if not late:
                return self._finish_reach(step, t)
            end = t
            for s, e in late.items():
                dp = self.person.correction_gain * self.belief.hand_delta(e)
                self._corrections[s] += dp
                duration = float(self._rng.uniform(*self.person.correction_duration_s))
                self._subs[s].append(_Submovement(t, duration, dp, np.zeros(3)))
                end = max(end, t + duration)
            self._phase, self._phase_until = "moving", end
            return False
        error = step.target - p_seen.mean(axis=0) + self._rng.normal(0.0, sigma, 3)
        if np.linalg.norm(error) <= step.tol:
            return self._finish_reach(step, t)
        correction = self.person.correction_gain * self.belief.hand_delta(error)
        self._corrections += correction
        self._carry(step, t, correction)
        return False

    def _finish_reach(self, step: Reach | Carry, t: float) -> bool:
        self._bias += self.person.adaptation_rate * self._corrections
        self._phase, self._phase_until = "pausing", t + self._time(step.pause)
        return self._advance(t) if step.pause <= 0.0 else False

    # ---- the motor output -------------------------------------------------------------

    def _nominal(self, t: float, fold: bool = False) -> tuple[np.ndarray, list[Rotation]]:
        """(2, 3) positions [m] and orientations of the motor plan at ``t`` (``fold``:
        submovements that ended become part of the base pose)."""
        position = self._base.copy()
        rotations = list(self._base_rot)
        for side in SIDES:
            keep = []
            for sub in self._subs[side]:
                dp, dr = sub.offset(t)
                if fold and t >= sub.end:
                    self._base[side] = self._base[side] + dp
                    self._base_rot[side] = Rotation.from_rotvec(dr) * self._base_rot[side]
                    position[side] += dp
                    rotations[side] = Rotation.from_rotvec(dr) * rotations[side]
                    continue
                keep.append(sub)
                position[side] += dp
                rotations[side] = Rotation.from_rotvec(dr) * rotations[side]
            if fold:
                self._subs[side] = keep
        return position, rotations

    def _mirror_step(self, t: float, moving: tuple[Side, ...]) -> None:
        """Start, continue or end the mirror-movement run for a step moving ``moving``."""
        if self.mirror_coupling == 0.0 or not moving:
            return  # holds, grips and waits keep a run going
        if len(moving) == 1:
            (working,) = moving
            still = working.other
            if self._mirror_run is not None and self._mirror_run[0] == still:
                return
            self._end_mirror_run(t)
            self._mirror_run = (still, self._nominal(t)[0][working].copy())
        else:
            self._end_mirror_run(t)

    def _end_mirror_run(self, t: float) -> None:
        if self._mirror_run is None:
            return
        still, _ = self._mirror_run
        still_position = self._nominal(t)[0]
        run_offset = self._mirror_offset(t, still_position) - self._fading(t)
        self._mirror_run = None
        self._mirror_fades.append((still, t, run_offset[still].copy()))

    def _fading(self, t: float) -> np.ndarray:
        """(2, 3) [m] what is left of ended runs' offsets, each fading out linearly over
        MIRROR_FADE (so that an offset never snaps back)."""
        out = np.zeros((2, 3))
        self._mirror_fades = [f for f in self._mirror_fades if t - f[1] < MIRROR_FADE]
        for side, t_end, offset in self._mirror_fades:
            out[side] += (1.0 - (t - t_end) / MIRROR_FADE) * offset
        return out

    def _mirror_offset(self, t: float, position: np.ndarray) -> np.ndarray:
        """(2, 3) [m] the still hand's mirror movement at ``t``."""
        out = self._fading(t)
        if self._mirror_run is not None:
            still, work_start = self._mirror_run
            out[still] += self.mirror_coupling * _MIRROR * (position[still.other] - work_start)
        return out


__all__ = [
    "Carry",
    "ClosedLoopConfig",
    "ClosedLoopOperator",
    "ClosedLoopPerson",
    "Grip",
    "Hold",
    "MappingBelief",
    "Move",
    "Program",
    "Reach",
    "Step",
    "StepRecord",
    "WaitUntil",
]
