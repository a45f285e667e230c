"""Family A's person model: the population's ranges (:class:`GeneratorConfig`), one
simulated person drawn from them (:class:`OperatorStyle`) and their rest pose.

Shared by the labelled-motion generator (:mod:`.submovement_operator`) and the scenarios'
closed-loop operator (:mod:`.closed_loop_operator`). Tracking frame: x forward, y left,
z up; metres; quaternions x, y, z, w.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from typing import NoReturn

import numpy as np
from scipy.spatial.transform import Rotation

from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import SIDES, Side

OUTWARD = np.array([1.0, -1.0])  # sign of "away from the midline" along y, indexed by Side


Range = tuple[float, float]


@dataclass(frozen=True)
class GeneratorConfig:
    """Every parameter of the simulated operator, in one place (SI units, radians).

    A ``Range`` field ``(lo, hi)`` is a population range. Operator-level fields (first
    table) are drawn uniformly once per :class:`OperatorStyle`. Action-level fields (second
    table) are drawn per movement: speeds log-normally around the range's geometric centre
    times the operator's ``speed_factor``, amplitudes likewise with ``amplitude_factor``
    (``reach_scale`` for reach and carry distances), always clipped to the range; durations
    uniformly and then scaled by a log-normal factor of spread ``timing_variability``.

    Operator population (one value per simulated person):

    ============================ ==================== ==============================================
    field                        default              meaning
    ============================ ==================== ==============================================
    speed_factor                 (0.7, 1.4)           scales the centre of every speed range
    amplitude_factor             (0.8, 1.25)          scales work / carry / idle-motion amplitudes
    reach_scale                  (0.85, 1.15)         arm length: scales reach and carry distances
    rest_separation              (0.25, 0.45) m       distance between the hands at rest
    rest_forward                 (0.28, 0.40) m       rest hand x (in front of the body)
    rest_height                  (0.95, 1.12) m       rest hand z (about elbow height)
    rest_pronation               (0.0, 0.6) rad       palms-facing → palms-down turn at rest
    right_dominant_probability   0.85                 P(right-handed operator)
    dominant_bias                (0.6, 0.8)           P(dominant hand is the active one)
    tremor_amplitude             (1e-4, 1e-3) m       tremor RMS (3-D displacement) per hand
    tremor_frequency             (8.0, 12.0) Hz       tremor centre frequency (also the band)
    tremor_spread                0.6 Hz               tremor components lie within ± this
    rotation_tremor              (5e-4, 3e-3) rad     rotation tremor RMS (3-D; 0.03-0.17°)
    drift_amplitude              (5e-4, 2e-3) m       postural drift RMS (3-D) per hand
    drift_band                   (0.02, 0.25) Hz      drift frequency band
    rotation_drift               (2e-3, 5e-3) rad     slow rotation drift RMS (3-D; 0.1-0.3°)
    velocity_skew                (-0.2, 0.4)          mean profile skew k (> 0: early peak)
    skew_spread                  0.25                 per-movement std of k around the mean
    timing_variability           (0.05, 0.25)         log-normal spread of durations and pauses
    work_style_concentration     2.0                  Dirichlet concentration of stir/twist/scrub
    noise_scale                  (1.0, 1.0)           multiplies tremor_amplitude and
                                                      rotation_tremor (training augmentation,
                                                      noise-robustness tests)
    ============================ ==================== ==============================================

    Actions (per movement):

    ============================ ==================== ==============================================
    reach_distance               (0.2, 0.6) m         seeking reach length (× reach_scale)
    reach_peak_speed             (0.6, 1.5) m/s       seeking peak speed (× speed_factor)
    reach_wrist_turn             (0.15, 0.8) rad      wrist rotation during a reach
    grasp_pause                  (0.25, 0.7) s        pause at the end of a reach (null)
    transition_peak_speed        (0.35, 0.8) m/s      null moves: bring back, rest, approach, ...
    work_distance                (0.12, 0.5) m        held hand → working-hand centre
    work_duration                (1.5, 3.5) s         one-hand-fixed episode length
    stir_radius                  (0.03, 0.07) m       stirring circle radius
    scrub_amplitude              (0.03, 0.08) m       scrubbing half-stroke
    work_peak_speed              (0.05, 0.8) m/s      stir / scrub peak speed (slow careful
                                                      work included)
    twist_amplitude              (0.5, 1.2) rad       twisting half-angle
    discrete_work_probability    0.35                 P(the work is discrete manipulation:
                                                      2-5 small moves near the held object
                                                      with pauses and wrist flicks, e.g. a
                                                      lid; else stir / twist / scrub)
    twist_peak_speed                                  (2.0, 6.0) rad/s twisting peak angular speed
    handover_approach_speed      (0.5, 1.2) m/s       giving hand's peak approach speed
    handover_receiver_share      (0.2, 0.45)          part of the gap the receiving hand covers
    handover_separation_ratio    (0.4, 0.7)           separation / approach peak speed
    handover_contact_distance    (0.06, 0.12) m       hand distance at contact
    handover_hold                (0.2, 0.6) s         contact duration
    object_width                 (0.12, 0.6) m        two-handed object (hand distance)
    carry_distance               (0.12, 0.4) m        one carry submovement (× reach_scale)
    carry_rotation               (0.15, 0.7) rad      object turn per submovement
    carry_peak_speed             (0.2, 0.45) m/s      object peak speed
    carry_moves                  (3, 5)               submovements per carry (integers)
    idle_duration                (0.5, 2.5) s         idle (both still) episode
    independent_duration         (1.5, 4.0) s         independent-motion episode
    ============================ ==================== ==============================================

    Sequence grammar (relative macro weights, ≥ 0) and workspace:

    ============================ ==================== ==============================================
    weight_fetch                 2.5                  hands free: seek + bring back
    weight_fetch_pass            3.0                  hands free: seek + hand over
    weight_carry                 3.0                  hands free: grasp + carry + release
    weight_work_free             0.5                  hands free: hold a table object + work on it
    weight_stack                 1.0                  hands free: reach and place, 2-4 rounds
    weight_idle                  0.8                  hands free: idle
    weight_independent           0.8                  hands free: independent motion
    weight_work_held             0.8                  holding: work on the held object
    weight_fetch_tool            1.5                  holding: other hand seeks, then works
    weight_handover              1.5                  holding: pass the object over
    weight_put_down              0.5                  holding: put it down (grows while holding)
    balance_strength             3.0                  0: none; > 0 boosts under-represented labels
    null_share                   0.3                  target share of null for the balancing
    pause_probability            0.1                  P(idle / independent pause after a macro)
    workspace_min                (0.15, -0.6, 0.8) m  hands stay inside this box ...
    workspace_max                (0.75, 0.6, 1.5) m   ... and this one
    workspace_margin             0.05 m               movement targets keep this far inside
    min_hand_distance            0.04 m               hands never come closer than this
    ============================ ==================== ==============================================

    Raises :class:`ConfigError` naming the field for a malformed or out-of-domain value.
    """

    # operator population
    speed_factor: Range = (0.7, 1.4)
    amplitude_factor: Range = (0.8, 1.25)
    reach_scale: Range = (0.85, 1.15)
    rest_separation: Range = (0.25, 0.45)
    rest_forward: Range = (0.28, 0.40)
    rest_height: Range = (0.95, 1.12)
    rest_pronation: Range = (0.0, 0.6)
    right_dominant_probability: float = 0.85
    dominant_bias: Range = (0.6, 0.8)
    tremor_amplitude: Range = (1e-4, 1e-3)
    tremor_frequency: Range = (8.0, 12.0)
    tremor_spread: float = 0.6
    rotation_tremor: Range = (5e-4, 3e-3)
    drift_amplitude: Range = (5e-4, 2e-3)
    drift_band: Range = (0.02, 0.25)
    rotation_drift: Range = (2e-3, 5e-3)
    velocity_skew: Range = (-0.2, 0.4)
    skew_spread: float = 0.25
    timing_variability: Range = (0.05, 0.25)
    work_style_concentration: float = 2.0
    noise_scale: Range = (1.0, 1.0)
    # actions
    reach_distance: Range = (0.2, 0.6)
    reach_peak_speed: Range = (0.6, 1.5)
    reach_wrist_turn: Range = (0.15, 0.8)
    grasp_pause: Range = (0.25, 0.7)
    transition_peak_speed: Range = (0.35, 0.8)
    work_distance: Range = (0.12, 0.5)
    work_duration: Range = (1.5, 3.5)
    stir_radius: Range = (0.03, 0.07)
    scrub_amplitude: Range = (0.03, 0.08)
    work_peak_speed: Range = (0.05, 0.8)
    twist_amplitude: Range = (0.5, 1.2)
    discrete_work_probability: float = 0.35
    twist_peak_speed: Range = (2.0, 6.0)
    handover_approach_speed: Range = (0.5, 1.2)
    handover_receiver_share: Range = (0.2, 0.45)
    handover_separation_ratio: Range = (0.4, 0.7)
    handover_contact_distance: Range = (0.06, 0.12)
    handover_hold: Range = (0.2, 0.6)
    object_width: Range = (0.12, 0.6)
    carry_distance: Range = (0.12, 0.4)
    carry_rotation: Range = (0.15, 0.7)
    carry_peak_speed: Range = (0.2, 0.45)
    carry_moves: tuple[int, int] = (3, 5)
    idle_duration: Range = (0.5, 2.5)
    independent_duration: Range = (1.5, 4.0)
    # grammar
    weight_fetch: float = 2.5
    weight_fetch_pass: float = 3.0
    weight_carry: float = 3.0
    weight_work_free: float = 0.5
    weight_stack: float = 1.0
    weight_idle: float = 0.8
    weight_independent: float = 0.8
    weight_work_held: float = 0.8
    weight_fetch_tool: float = 1.5
    weight_handover: float = 1.5
    weight_put_down: float = 0.5
    balance_strength: float = 3.0
    null_share: float = 0.3
    pause_probability: float = 0.1
    # workspace
    workspace_min: tuple[float, float, float] = (0.15, -0.6, 0.8)
    workspace_max: tuple[float, float, float] = (0.75, 0.6, 1.5)
    workspace_margin: float = 0.05
    min_hand_distance: float = 0.04

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            rule = _RULES[f.name]
            object.__setattr__(self, f.name, rule(f.name, value))
        lo, hi = np.array(self.workspace_min), np.array(self.workspace_max)
        inner = hi - lo - 2.0 * self.workspace_margin
        if np.any(inner < 0.3):
            raise ConfigError(
                "GeneratorConfig.workspace_max must exceed workspace_min by at least "
                f"0.3 m + 2 × workspace_margin on every axis, got {self.workspace_min} .. "
                f"{self.workspace_max} with margin {self.workspace_margin}"
            )
        rest_lo = np.array(
            [self.rest_forward[0], -self.rest_separation[1] / 2, self.rest_height[0]]
        )
        rest_hi = np.array([self.rest_forward[1], self.rest_separation[1] / 2, self.rest_height[1]])
        if np.any(rest_lo < lo + self.workspace_margin) or np.any(
            rest_hi > hi - self.workspace_margin
        ):
            raise ConfigError(
                "GeneratorConfig.rest_forward / rest_separation / rest_height put the rest "
                "pose outside the workspace (minus workspace_margin); widen workspace_min/max "
                "or move the rest ranges"
            )
        free = (self.weight_fetch, self.weight_fetch_pass, self.weight_carry, self.weight_stack)
        if sum(free) + self.weight_work_free <= 0.0:
            raise ConfigError(
                "GeneratorConfig.weight_fetch, weight_fetch_pass, weight_carry, weight_stack "
                "and weight_work_free are all 0: no action could start from free hands"
            )


def _fail(name: str, problem: str) -> NoReturn:
    raise ConfigError(f"GeneratorConfig.{name} {problem}")


def _number(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        _fail(name, f"must be a number, got {value!r}")
    v = float(value)  # type: ignore[arg-type]
    if not math.isfinite(v):
        _fail(name, f"must be finite, got {value!r}")
    return v


def _range_rule(
    low: float, high: float = math.inf, positive: bool = False
) -> Callable[[str, object], tuple[float, float]]:
    def check(name: str, value: object) -> tuple[float, float]:
        if not isinstance(value, (tuple, list)) or len(value) != 2:
            _fail(name, f"must be a (low, high) pair, got {value!r}")
        lo, hi = (_number(name, v) for v in value)  # type: ignore[union-attr]
        if lo > hi:
            _fail(name, f"must have low <= high, got {value!r}")
        if lo < low or hi > high or (positive and lo <= 0.0):
            bound = f"> {low}" if positive else f">= {low}"
            _fail(name, f"must lie in [{low}, {high}] ({bound}), got {value!r}")
        return (lo, hi)

    return check


def _scalar_rule(low: float, high: float = math.inf) -> Callable[[str, object], float]:
    def check(name: str, value: object) -> float:
        v = _number(name, value)
        if not low <= v <= high:
            _fail(name, f"must lie in [{low}, {high}], got {value!r}")
        return v

    return check


def _int_range_rule(name: str, value: object) -> tuple[int, int]:
    ok = isinstance(value, (tuple, list)) and len(value) == 2
    if ok:
        ok = all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in value)
    if not ok or not 1 <= int(value[0]) <= int(value[1]) <= 10:  # type: ignore[index]
        _fail(name, f"must be a pair of integers 1 <= low <= high <= 10, got {value!r}")
    return (int(value[0]), int(value[1]))  # type: ignore[index]


def _vector_rule(name: str, value: object) -> tuple[float, float, float]:
    if not isinstance(value, (tuple, list)) or len(value) != 3:
        _fail(name, f"must be an (x, y, z) triple in metres, got {value!r}")
    x, y, z = (_number(name, v) for v in value)  # type: ignore[union-attr]
    return (x, y, z)


_RULES: dict[str, Callable[[str, object], object]] = {
    "speed_factor": _range_rule(0.1, 10.0, positive=True),
    "amplitude_factor": _range_rule(0.1, 10.0, positive=True),
    "reach_scale": _range_rule(0.1, 10.0, positive=True),
    "rest_separation": _range_rule(0.1, 1.0),
    "rest_forward": _range_rule(0.0, 2.0),
    "rest_height": _range_rule(-5.0, 5.0),
    "rest_pronation": _range_rule(-math.pi / 2, math.pi / 2),
    "right_dominant_probability": _scalar_rule(0.0, 1.0),
    "dominant_bias": _range_rule(0.0, 1.0),
    "tremor_amplitude": _range_rule(0.0, 0.01),
    "tremor_frequency": _range_rule(1.0, 30.0, positive=True),
    "tremor_spread": _scalar_rule(0.0, 5.0),
    "rotation_tremor": _range_rule(0.0, 0.1),
    "drift_amplitude": _range_rule(0.0, 0.02),
    "drift_band": _range_rule(0.001, 2.0, positive=True),
    "rotation_drift": _range_rule(0.0, 0.1),
    "velocity_skew": _range_rule(-0.8, 0.8),
    "skew_spread": _scalar_rule(0.0, 1.0),
    "timing_variability": _range_rule(0.0, 1.0),
    "work_style_concentration": _scalar_rule(0.01, 1e6),
    "noise_scale": _range_rule(0.0, 10.0),
    "reach_distance": _range_rule(0.05, 1.0, positive=True),
    "reach_peak_speed": _range_rule(0.05, 5.0, positive=True),
    "reach_wrist_turn": _range_rule(0.0, math.pi),
    "grasp_pause": _range_rule(0.0, 5.0),
    "transition_peak_speed": _range_rule(0.02, 5.0, positive=True),
    "work_distance": _range_rule(0.1, 0.6, positive=True),
    "work_duration": _range_rule(0.5, 60.0, positive=True),
    "stir_radius": _range_rule(0.005, 0.09, positive=True),
    "scrub_amplitude": _range_rule(0.005, 0.09, positive=True),
    "work_peak_speed": _range_rule(0.02, 5.0, positive=True),
    "twist_amplitude": _range_rule(0.05, math.pi, positive=True),
    "twist_peak_speed": _range_rule(0.1, 20.0, positive=True),
    "handover_approach_speed": _range_rule(0.05, 5.0, positive=True),
    "handover_receiver_share": _range_rule(0.0, 0.5),
    "handover_separation_ratio": _range_rule(0.05, 1.0, positive=True),
    "handover_contact_distance": _range_rule(0.06, 0.3, positive=True),
    "handover_hold": _range_rule(0.0, 5.0),
    "object_width": _range_rule(0.1, 1.0, positive=True),
    "carry_distance": _range_rule(0.05, 1.0, positive=True),
    "carry_rotation": _range_rule(0.0, math.pi),
    "carry_peak_speed": _range_rule(0.02, 5.0, positive=True),
    "carry_moves": _int_range_rule,
    "idle_duration": _range_rule(0.1, 60.0, positive=True),
    "independent_duration": _range_rule(0.5, 60.0, positive=True),
    "weight_fetch": _scalar_rule(0.0),
    "weight_fetch_pass": _scalar_rule(0.0),
    "weight_carry": _scalar_rule(0.0),
    "weight_work_free": _scalar_rule(0.0),
    "weight_stack": _scalar_rule(0.0),
    "weight_idle": _scalar_rule(0.0),
    "weight_independent": _scalar_rule(0.0),
    "weight_work_held": _scalar_rule(0.0),
    "weight_fetch_tool": _scalar_rule(0.0),
    "weight_handover": _scalar_rule(0.0),
    "weight_put_down": _scalar_rule(0.0),
    "balance_strength": _scalar_rule(0.0, 10.0),
    "null_share": _scalar_rule(0.0, 0.9),
    "pause_probability": _scalar_rule(0.0, 1.0),
    "discrete_work_probability": _scalar_rule(0.0, 1.0),
    "workspace_min": _vector_rule,
    "workspace_max": _vector_rule,
    "workspace_margin": _scalar_rule(0.0, 0.2),
    "min_hand_distance": _scalar_rule(0.0, 0.055),
}


# --------------------------------------------------------------------------------------
# One simulated person


@dataclass(frozen=True)
class OperatorStyle:
    """One simulated person: concrete values drawn from a :class:`GeneratorConfig`.

    Attributes (units as in the config table):
        speed_factor, amplitude_factor, reach_scale: style multipliers (1 = average).
        rest_separation: hand distance at rest (m); rest_forward, rest_height: rest hand x
            and z (m); rest_pronation: rest palm turn (rad, 0 = palms facing each other).
        dominant: the dominant hand; dominant_bias: P(the dominant hand is the active one
            in a one-hand action).
        tremor_amplitude (m), tremor_frequency (Hz), rotation_tremor (rad),
            drift_amplitude (m), rotation_drift (rad): RMS of the 3-D noise vectors.
        velocity_skew: mean skew k of movement profiles (> 0: early velocity peak).
        timing_variability: log-normal spread of durations.
        work_mix: probabilities of (stir, twist, scrub) when working with one hand.
    """

    speed_factor: float
    amplitude_factor: float
    reach_scale: float
    rest_separation: float
    rest_forward: float
    rest_height: float
    rest_pronation: float
    dominant: Side
    dominant_bias: float
    tremor_amplitude: float
    tremor_frequency: float
    rotation_tremor: float
    drift_amplitude: float
    rotation_drift: float
    velocity_skew: float
    timing_variability: float
    work_mix: tuple[float, float, float]

    def __post_init__(self) -> None:
        if not isinstance(self.dominant, Side):
            raise ConfigError(f"OperatorStyle.dominant must be a Side, got {self.dominant!r}")
        for f in fields(self):
            if f.name in ("dominant", "work_mix"):
                continue
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"OperatorStyle.{f.name} must be a finite number, got {v!r}")
        mix = np.asarray(self.work_mix, dtype=float)
        if mix.shape != (3,) or np.any(mix < 0.0) or not math.isclose(mix.sum(), 1.0):
            raise ConfigError(
                f"OperatorStyle.work_mix must be 3 probabilities summing to 1, "
                f"got {self.work_mix!r}"
            )

    @staticmethod
    def sample(rng: np.random.Generator, config: GeneratorConfig) -> OperatorStyle:
        """Draw one operator: every operator-level range uniformly, handedness by
        ``right_dominant_probability``, the work mix from a Dirichlet distribution, then
        the tremor amplitudes times a ``noise_scale`` draw (last, so the default (1, 1)
        leaves every other draw as it was)."""

        values: dict[str, object] = {}
        for f in fields(OperatorStyle):
            if f.name == "dominant":
                right = bool(rng.random() < config.right_dominant_probability)
                values[f.name] = Side.RIGHT if right else Side.LEFT
            elif f.name == "work_mix":
                mix = rng.dirichlet(np.full(3, config.work_style_concentration))
                values[f.name] = tuple(float(m) for m in mix / mix.sum())
            else:
                lo, hi = getattr(config, f.name)
                values[f.name] = float(rng.uniform(lo, hi))
        scale = float(rng.uniform(*config.noise_scale))
        for name in ("tremor_amplitude", "rotation_tremor"):
            values[name] = scale * values[name]  # type: ignore[operator]
        return OperatorStyle(**values)  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, object]:
        """JSON-ready parameters (``dominant`` as ``"left"`` / ``"right"``)."""
        d = asdict(self)
        d["dominant"] = self.dominant.label
        d["work_mix"] = dict(zip(("stir", "twist", "scrub"), self.work_mix))
        return d


def rest_rotations(style: OperatorStyle) -> list[Rotation]:
    """The rest orientation of each hand (indexed by Side)."""
    # palms facing each other, fingers forward; pronation turns the palms down
    return [
        Rotation.from_rotvec([-OUTWARD[side] * (math.pi / 2 - style.rest_pronation), 0, 0])
        for side in SIDES
    ]


def rest_pose(style: OperatorStyle) -> tuple[np.ndarray, np.ndarray]:
    """The person's rest pose: (2, 3) hand positions [m] and (2, 4) quaternions (x, y, z,
    w), tracking frame: hands ``rest_separation`` apart at ``rest_forward`` and
    ``rest_height``, palms facing each other, fingers forward, turned palm-down by
    ``rest_pronation``."""
    sep = style.rest_separation
    position = np.array(
        [[style.rest_forward, OUTWARD[side] * sep / 2.0, style.rest_height] for side in SIDES]
    )
    return position, np.stack([r.as_quat() for r in rest_rotations(style)])


__all__ = [
    "OUTWARD",
    "GeneratorConfig",
    "OperatorStyle",
    "Range",
    "rest_pose",
    "rest_rotations",
]
