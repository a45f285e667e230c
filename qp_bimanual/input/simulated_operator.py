"""A simulated human operator: labelled, human-like two-hand motion (SPEC sections 2, 3, 9).

The generator produces continuous hand poses in the operator's tracking frame (x forward,
y left, z up; metres; quaternions x, y, z, w) together with a per-sample action label from
:data:`qp_bimanual.actions.ACTION_LABELS`, for training and testing the action classifier.
Every class has the kinematic signature the paper (section 2.1) found in people:

* ``fixed_offset``: both hands hold one rigid object that is carried, lifted and turned;
  their relative pose is constant up to the hands' independent postural drift and tremor.
* ``<side>_hand_fixed``: the named hand holds still (tremor and drift only) while the other
  hand works 0.1-0.35 m from it: stirring (circles), twisting (wrist rotation, 2-6 rad/s) or
  scrubbing (back and forth).
* ``self_handover``: the hands come together fast with a long deceleration, touch (hand
  distance 0.06-0.12 m) and hold briefly, then separate more slowly. The whole episode is
  labelled.
* ``<side>_hand_seeking``: the named hand reaches 0.2-0.6 m away from the other hand (peak
  speed 0.6-1.5 m/s); the other hand is still. The grasp pause at the end of the reach
  and the return trip are null.
* ``null``: idle, independent (uncorrelated) motion of both hands, and the transitions
  between actions (bringing an object back, approaching a work pose, grasping and releasing
  a big object, putting something down, returning to rest).

Motion model. A segment moves each hand by a sum of *submovements* (Flash & Hogan style):
a displacement ``dp`` (m) and a world-frame rotation vector ``dr`` (rad), each following a
beta-shaped velocity profile ``v(s) ∝ s^(a-1) (1-s)^(b-1)`` on the normalised time
``s ∈ [0, 1]``. ``a = b = 3`` is exactly the quintic minimum-jerk profile; ``a = 3 - k``,
``b = 3 + k`` skews the peak earlier (``k > 0``, longer deceleration) or later (``k < 0``).
Rhythmic work adds an oscillation with a smooth amplitude envelope. The hand orientation is
``R(t) = exp([Σ dr_k s_k(t)]×) R_start``. Every segment starts exactly where the previous
one ended, with zero velocity, so positions and orientations are continuous (C¹).

On top of the nominal motion every hand gets, independently: physiological tremor (a sum of
sines near the operator's tremor frequency, 8-12 Hz, 0.1-1 mm RMS), slow postural drift
(sines at 0.02-0.25 Hz, a few mm) and the same two kinds of rotation noise (a fraction of a
degree). Noise is a pure function of time, so samples may be taken at any (jittered) times.
(The fixed-offset hands therefore keep their relative pose up to these independent errors.)

Sequences. A small Markov chain over task *macros* chains the building blocks; its state is
which hand (if any) holds an object. With free hands: fetch an object (seek, bring back),
fetch and pass it (seek, self-handover), stack things (seek, place; repeated), carry a big
object (grasp, carry, release), hold a table object and work on it, idle, independent
motion. Holding: work on it with the other hand, fetch a tool with the other hand and work,
pass it over, put it down. Short idle pauses follow a macro now and then. The dominant hand
does most seeking and working (``dominant_bias``), and the chain is steered toward class
balance (``balance_strength``) so that every label is well represented within minutes.

Every tunable number lives in :class:`GeneratorConfig`; one simulated person is an
:class:`OperatorStyle`; :class:`SimulatedOperator` turns (style, seed) into a labelled
:class:`~qp_bimanual.input.trajectory_file.HandTrajectory`; :class:`SimulatedOperatorSource`
replays one as a :class:`~qp_bimanual.hands.HandSource`; :func:`generate_dataset` writes a
labelled CSV per operator and a JSON manifest.

These are simulated operators, not people; nothing generated here is a human-subject result.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields
from functools import partial
from pathlib import Path
from typing import NoReturn

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.special import betainc

from qp_bimanual.actions import ACTION_LABELS, NULL_LABEL
from qp_bimanual.errors import ConfigError
from qp_bimanual.guards import tick_count
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.input.operator_dataset import MANIFEST_NAME, class_counts, write_operator_dataset
from qp_bimanual.input.sources import ReplaySource
from qp_bimanual.input.trajectory_file import HandTrajectory

__all__ = [
    "MANIFEST_NAME",
    "GeneratorConfig",
    "OperatorStyle",
    "SegmentInfo",
    "SimulatedOperator",
    "SimulatedOperatorSource",
    "class_counts",
    "generate_dataset",
]


_OUT = np.array([1.0, -1.0])  # sign of "away from the midline" along y, indexed by Side
_FIXED = "fixed_offset"
_HANDOVER = "self_handover"


def _fixed_label(side: Side) -> str:
    return f"{side.label}_hand_fixed"


def _seeking_label(side: Side) -> str:
    return f"{side.label}_hand_seeking"


# --------------------------------------------------------------------------------------
# Configuration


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


# --------------------------------------------------------------------------------------
# Motion primitives (vectorised over the sample times of one segment)


def _beta_peak(a: float, b: float) -> float:
    """Peak of the Beta(a, b) density = peak speed / mean speed of a profiled move."""
    m = (a - 1.0) / (a + b - 2.0)
    log_b = math.lgamma(a) + math.lgamma(b) - math.lgamma(a + b)
    return math.exp((a - 1.0) * math.log(m) + (b - 1.0) * math.log(1.0 - m) - log_b)


def min_jerk(s: np.ndarray | float) -> np.ndarray:
    """Quintic min-jerk profile 10s³ − 15s⁴ + 6s⁵ on s ∈ [0, 1] (clamped): zero velocity
    and acceleration at both ends, peak rate 1.875 at s = 0.5."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


@dataclass(frozen=True)
class _Move:
    """A submovement: ``dp`` (m) and world rotation vector ``dr`` (rad) over
    ``[start, start + duration]`` (s, segment time) with a Beta(a, b) velocity profile."""

    start: float
    duration: float
    dp: np.ndarray
    dr: np.ndarray
    a: float = 3.0
    b: float = 3.0

    @property
    def end(self) -> float:
        return self.start + self.duration

    def progress(self, tau: np.ndarray) -> np.ndarray:
        s = np.clip((tau - self.start) / self.duration, 0.0, 1.0)
        return betainc(self.a, self.b, s)


@dataclass(frozen=True)
class _Oscillation:
    """Rhythmic work: ``E(τ) (c cos φ + s sin φ)`` for position (m) and rotation vector
    (rad), with a min-jerk amplitude envelope ``E`` (zero at both ends) and a slowly
    frequency-modulated phase ``φ`` (rad)."""

    duration: float
    ramp: float
    freq: float  # Hz
    fm_depth: float
    fm_freq: float  # Hz
    fm_phase: float
    pos_c: np.ndarray
    pos_s: np.ndarray
    rot_c: np.ndarray
    rot_s: np.ndarray

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        env = min_jerk(tau / self.ramp) * min_jerk((self.duration - tau) / self.ramp)
        w = 2.0 * math.pi * self.fm_freq
        fm = (self.fm_depth / w) * (math.cos(self.fm_phase) - np.cos(w * tau + self.fm_phase))
        phi = 2.0 * math.pi * self.freq * (tau + fm)
        c = (env * np.cos(phi))[:, None]
        s = (env * np.sin(phi))[:, None]
        return c * self.pos_c + s * self.pos_s, c * self.rot_c + s * self.rot_s


@dataclass(frozen=True)
class _HandPlan:
    """What one hand does in a segment: submovements plus an optional oscillation."""

    moves: tuple[_Move, ...] = ()
    oscillation: _Oscillation | None = None

    @property
    def end(self) -> float:
        return max((m.end for m in self.moves), default=0.0)

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dp, dr = _sum_moves(self.moves, tau)
        if self.oscillation is not None:
            op, orot = self.oscillation.evaluate(tau)
            dp += op
            dr += orot
        return dp, dr


_STILL = _HandPlan()


def _sum_moves(moves: tuple[_Move, ...], tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Displacement (T, 3) [m] and rotation vector (T, 3) [rad] of summed submovements."""
    dp = np.zeros((tau.shape[0], 3))
    dr = np.zeros((tau.shape[0], 3))
    for m in moves:
        s = m.progress(tau)[:, None]
        dp += s * m.dp
        dr += s * m.dr
    return dp, dr


@dataclass(frozen=True)
class _HandsMotion:
    """Independent plans for the two hands, indexed by Side."""

    plans: tuple[_HandPlan, _HandPlan]

    def evaluate(self, tau: np.ndarray, p0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dp = np.zeros((tau.shape[0], 2, 3))
        dr = np.zeros((tau.shape[0], 2, 3))
        for side in SIDES:
            dp[:, side], dr[:, side] = self.plans[side].evaluate(tau)
        return dp, dr


@dataclass(frozen=True)
class _RigidMotion:
    """Both hands attached to one object: its centre moves by the submovements' ``dp``
    and it turns about its centre by their ``dr``; the hands follow rigidly."""

    moves: tuple[_Move, ...]

    def evaluate(self, tau: np.ndarray, p0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        centre = p0.mean(axis=0)
        dc, rv = _sum_moves(self.moves, tau)
        turn = Rotation.from_rotvec(rv)
        dp = np.zeros((tau.shape[0], 2, 3))
        for side in SIDES:
            arm = p0[side] - centre
            dp[:, side] = dc + turn.apply(arm) - arm
        return dp, np.repeat(rv[:, None, :], 2, axis=1)


_Motion = _HandsMotion | _RigidMotion


@dataclass(frozen=True)
class _Segment:
    kind: str
    label: str
    start: float
    duration: float
    active: Side | None
    p0: np.ndarray  # (2, 3) m
    q0: np.ndarray  # (2, 4) x, y, z, w
    motion: _Motion

    def positions(self, tau: np.ndarray) -> np.ndarray:
        dp, _ = self.motion.evaluate(tau, self.p0)
        return self.p0 + dp

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nominal positions (m, (n, 2, 3)) and quaternions ((n, 2, 4)) at segment times."""
        dp, dr = self.motion.evaluate(tau, self.p0)
        quat = np.empty((tau.shape[0], 2, 4))
        for side in SIDES:
            rot = Rotation.from_rotvec(dr[:, side]) * Rotation.from_quat(self.q0[side])
            quat[:, side] = rot.as_quat()
        return self.p0 + dp, quat


@dataclass(frozen=True)
class SegmentInfo:
    """One planned building block: ``kind`` (e.g. ``"seek"``, ``"work_stir"``,
    ``"handover"``, ``"carry"``, ``"idle"``), its ``label`` (every sample with
    ``start <= t < end`` carries it), times in s, and ``active``: the named hand of a
    one-hand label (held hand for ``*_hand_fixed``, seeking hand, giving hand of a
    handover, the moving hand of a one-hand transition), else ``None``."""

    kind: str
    label: str
    start: float
    end: float
    active: Side | None


# --------------------------------------------------------------------------------------
# Noise: tremor and drift, a pure function of time


class PersonNoise:
    """Per-hand tremor and drift of position (m) and orientation (rotation vector, rad)."""

    _TREMOR_SINES = 5
    _DRIFT_SINES = 4

    def __init__(self, style: OperatorStyle, config: GeneratorConfig, rng: np.random.Generator):
        f_lo, f_hi = config.tremor_frequency
        spread = config.tremor_spread
        self._terms: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (f, phase, amp)
        for rms, tremor in (
            (style.tremor_amplitude, True),
            (style.drift_amplitude, False),
            (style.rotation_tremor, True),
            (style.rotation_drift, False),
        ):
            k = self._TREMOR_SINES if tremor else self._DRIFT_SINES
            shape = (2, 3, k)
            if tremor:
                freq = style.tremor_frequency + rng.uniform(-spread, spread, shape)
                freq = np.clip(freq, f_lo, f_hi)
            else:
                freq = np.exp(rng.uniform(*np.log(config.drift_band), shape))
            phase = rng.uniform(0.0, 2.0 * math.pi, shape)
            amp = rng.uniform(0.5, 1.0, shape)
            # ``rms`` is the RMS of the 3-D vector: rms/√3 per axis; Σ a²/2 = per-axis power
            amp *= rms * math.sqrt(2.0 / 3.0) / np.sqrt((amp**2).sum(axis=-1, keepdims=True))
            self._terms.append((freq, phase, amp))

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position offsets (n, 2, 3) m and rotation vectors (n, 2, 3) rad at times ``t``."""
        out = []
        for pair in ((0, 1), (2, 3)):
            acc = np.zeros((t.shape[0], 2, 3))
            for i in pair:
                freq, phase, amp = self._terms[i]
                for k in range(freq.shape[-1]):
                    arg = 2.0 * math.pi * freq[..., k] * t[:, None, None] + phase[..., k]
                    acc += amp[..., k] * np.sin(arg)
            out.append(acc)
        return out[0], out[1]


# --------------------------------------------------------------------------------------
# The planner: building blocks and the sequence grammar


class _Infeasible(Exception):
    """A sampled block would leave the workspace or bring the hands too close."""


_ATTEMPTS = 8
_CHECK_MARGIN = 0.015  # m: nominal motion keeps this far inside limits (room for noise)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _rest_rotations(style: OperatorStyle) -> list[Rotation]:
    # palms facing each other, fingers forward; pronation turns the palms down
    return [
        Rotation.from_rotvec([-_OUT[side] * (math.pi / 2 - style.rest_pronation), 0, 0])
        for side in SIDES
    ]


def rest_pose(style: OperatorStyle) -> tuple[np.ndarray, np.ndarray]:
    """The person's rest pose: (2, 3) hand positions [m] and (2, 4) quaternions (x, y, z,
    w), tracking frame: hands ``rest_separation`` apart at ``rest_forward`` and
    ``rest_height``, palms facing each other, fingers forward, turned palm-down by
    ``rest_pronation``."""
    sep = style.rest_separation
    position = np.array(
        [[style.rest_forward, _OUT[side] * sep / 2.0, style.rest_height] for side in SIDES]
    )
    return position, np.stack([r.as_quat() for r in _rest_rotations(style)])


class _Planner:
    """Builds the segment list for one operator from one random stream."""

    def __init__(self, style: OperatorStyle, config: GeneratorConfig, rng: np.random.Generator):
        self.s = style
        self.c = config
        self.rng = rng
        self.rest_pos = rest_pose(style)[0]
        self.rest_rot = _rest_rotations(style)
        lo, hi = np.array(config.workspace_min), np.array(config.workspace_max)
        self.box_lo = lo + config.workspace_margin
        self.box_hi = hi - config.workspace_margin
        self.check_lo = lo + _CHECK_MARGIN
        self.check_hi = hi - _CHECK_MARGIN
        self.min_distance = config.min_hand_distance + _CHECK_MARGIN
        self.pos = self.rest_pos + rng.normal(0.0, 0.01, (2, 3))
        self.quat = np.stack([r.as_quat() for r in self.rest_rot])
        self.t = 0.0
        self.holding: Side | None = None
        self.hold_count = 0
        self.segments: list[_Segment] = []
        self.label_time = dict.fromkeys(ACTION_LABELS, 0.0)
        self.targets = self._targets()

    # ---- random helpers --------------------------------------------------------------

    def _uniform(self, r: Range) -> float:
        return float(self.rng.uniform(r[0], r[1]))

    def _draw(self, r: Range, factor: float = 1.0) -> float:
        """Log-normal around the range's geometric centre × ``factor``, clipped to it."""
        lo, hi = r
        if hi <= lo or lo <= 0.0:
            return lo if hi <= lo else self._uniform(r) * factor
        centre = math.sqrt(lo * hi) * factor
        sigma = math.log(hi / lo) / 4.0
        return float(np.clip(centre * math.exp(sigma * self.rng.standard_normal()), lo, hi))

    def _speed(self, r: Range) -> float:
        return self._draw(r, self.s.speed_factor)

    def _time(self, nominal: float) -> float:
        """``nominal`` (s) with the operator's timing variability (log-normal)."""
        f = math.exp(self.s.timing_variability * self.rng.standard_normal())
        return nominal * min(max(f, 0.5), 2.0)

    def _shape(self, bias: float = 0.0, lo: float = -0.8, hi: float = 0.8) -> tuple[float, float]:
        """Beta profile (a, b) with skew k = style mean + bias + noise (k > 0: early peak)."""
        k = self.s.velocity_skew + bias + self.c.skew_spread * self.rng.standard_normal()
        k = min(max(k, lo), hi)
        return 3.0 - k, 3.0 + k

    def _axis(self, weights: tuple[float, float, float]) -> np.ndarray:
        return _unit(self.rng.normal(0.0, 1.0, 3) * np.asarray(weights) + 1e-9)

    def _clip(self, p: np.ndarray, margin: float = 0.0) -> np.ndarray:
        return np.clip(p, self.box_lo + margin, self.box_hi - margin)

    def _move(
        self,
        dp: np.ndarray,
        peak_speed: float,
        start: float = 0.0,
        dr: np.ndarray | None = None,
        shape: tuple[float, float] | None = None,
        min_duration: float = 0.3,
        angular_speed: float = 3.0,
    ) -> _Move:
        """A profiled move whose peak speed is ``peak_speed`` (m/s) for the translation and
        at most ``angular_speed`` (rad/s) for the rotation."""
        a, b = shape if shape is not None else self._shape()
        dr = np.zeros(3) if dr is None else np.asarray(dr, dtype=float)
        peak = _beta_peak(a, b)
        duration = max(
            float(np.linalg.norm(dp)) * peak / peak_speed,
            float(np.linalg.norm(dr)) * peak / angular_speed,
            min_duration,
        )
        return _Move(start, duration, np.asarray(dp, dtype=float), dr, a, b)

    def _rot(self, side: Side) -> Rotation:
        return Rotation.from_quat(self.quat[side])

    def _turn(
        self, side: Side, toward_rest: float, random: float, current: Rotation | None = None
    ) -> np.ndarray:
        """World rotation vector: ``toward_rest`` of the way back to the rest orientation
        plus a random turn of ``random`` rad (pronation-heavy axis)."""
        current = self._rot(side) if current is None else current
        back = (self.rest_rot[side] * current.inv()).as_rotvec() * toward_rest
        return back + self._axis((1.0, 0.5, 0.7)) * random

    # ---- segment bookkeeping ---------------------------------------------------------

    def _emit(
        self,
        kind: str,
        label: str,
        duration: float,
        motion: _Motion,
        active: Side | None = None,
        check: Callable[[np.ndarray], bool] | None = None,
    ) -> _Segment:
        seg = _Segment(kind, label, self.t, duration, active, self.pos.copy(), self.quat, motion)
        n = max(16, int(duration / 0.02) + 1)
        tau = np.linspace(0.0, duration, n)
        pos = seg.positions(tau)
        if np.any(pos < self.check_lo) or np.any(pos > self.check_hi):
            raise _Infeasible(kind)
        if np.min(np.linalg.norm(pos[:, 0] - pos[:, 1], axis=1)) < self.min_distance:
            raise _Infeasible(kind)
        if check is not None and not check(pos):
            raise _Infeasible(kind)
        end_pos, end_quat = seg.evaluate(np.array([duration]))
        self.segments.append(seg)
        self.label_time[label] += duration
        self.t += duration
        self.pos = end_pos[0]
        self.quat = end_quat[0]
        return seg

    def _snapshot(self) -> tuple:
        return (
            len(self.segments),
            self.t,
            self.pos.copy(),
            self.quat.copy(),
            self.holding,
            self.hold_count,
            dict(self.label_time),
        )

    def _restore(self, snap: tuple) -> None:
        n, self.t, pos, quat, self.holding, self.hold_count, label_time = snap
        self.pos, self.quat, self.label_time = pos.copy(), quat.copy(), dict(label_time)
        del self.segments[n:]

    def _attempt(self, block: Callable[..., None], *args: object) -> None:
        """Run ``block`` until it fits the workspace (new random draws each try)."""
        snap = self._snapshot()
        for _ in range(_ATTEMPTS):
            try:
                block(*args)
                return
            except _Infeasible:
                self._restore(snap)
        raise _Infeasible(getattr(block, "__name__", "block"))

    # ---- building blocks (null) ------------------------------------------------------

    def idle(self) -> None:
        """Both hands still (tremor and drift only)."""
        duration = self._time(self._uniform(self.c.idle_duration))
        self._emit("idle", NULL_LABEL, duration, _HandsMotion((_STILL, _STILL)))

    def rest(self) -> None:
        """Both hands return (asynchronously) to the rest pose; wrists turn back."""
        plans = []
        for side in SIDES:
            target = self._clip(self.rest_pos[side] + self.rng.normal(0.0, 0.02, 3))
            dp = target - self.pos[side]
            v = self._speed(self.c.transition_peak_speed)
            dr = self._turn(side, self.rng.uniform(0.8, 1.0), self.rng.uniform(0.0, 0.1))
            plans.append(_HandPlan((self._move(dp, v, self.rng.uniform(0.0, 0.3), dr),)))
        end = max(p.end for p in plans) + self._time(0.15)
        self._emit("rest", NULL_LABEL, end, _HandsMotion(tuple(plans)))

    def independent(self) -> None:
        """Both hands move independently (uncorrelated targets, timing and wrist turns)."""
        duration = self._time(self._uniform(self.c.independent_duration))
        plans = []
        for side in SIDES:
            p = self.pos[side].copy()
            moves: list[_Move] = []
            t0 = self.rng.uniform(0.0, 0.3 * duration)
            n_moves = int(self.rng.integers(1, 4))
            total_turn = self._turn(side, self.rng.uniform(0.3, 0.9), self.rng.uniform(0.1, 0.5))
            for _ in range(n_moves):
                reach = self.rng.uniform(0.08, 0.22) * self.s.amplitude_factor
                offset = _unit(self.rng.normal(0.0, 1.0, 3) * [1.0, 0.8, 1.0]) * reach
                offset[1] = _OUT[side] * abs(offset[1])  # stay on the own side
                target = self._clip(self.rest_pos[side] + offset)
                v = self._speed(self.c.transition_peak_speed)
                move = self._move(target - p, v, t0, total_turn / n_moves)
                moves.append(move)
                p = target
                t0 = move.start + move.duration * self.rng.uniform(0.6, 1.0)
            plans.append(_HandPlan(tuple(moves)))
        end = max(duration, max(p.end for p in plans) + 0.1)
        self._emit("independent", NULL_LABEL, end, _HandsMotion(tuple(plans)))

    def _work_point(self, side: Side) -> np.ndarray:
        """Where a hand holds an object in front of the body (near the midline)."""
        offset = [
            self.rng.uniform(0.02, 0.15),
            -_OUT[side] * self.rng.uniform(0.0, 0.1),
            self.rng.uniform(0.0, 0.12),
        ]
        return self._clip(self.rest_pos[side] + offset)

    def bring_back(self, side: Side, kind: str = "bring_back") -> None:
        """``side`` brings an object to the work area at moderate speed (null)."""
        other = side.other
        target = self._work_point(side)
        v = self._speed(self.c.transition_peak_speed)
        dr = self._turn(side, self.rng.uniform(0.5, 0.9), self.rng.uniform(0.05, 0.2))
        moves = (self._move(target - self.pos[side], v, 0.0, dr, self._shape(-0.1)),)
        plans = [_STILL, _STILL]
        plans[side] = _HandPlan(moves)
        if self.rng.random() < 0.3:  # the other hand adjusts a little meanwhile
            dp = self._clip(self.rest_pos[other] + self.rng.normal(0, 0.02, 3)) - self.pos[other]
            start = self.rng.uniform(0.0, moves[0].duration)
            plans[other] = _HandPlan((self._move(dp, 0.8 * v, start),))
        end = max(p.end for p in plans) + self._time(0.2)
        self._emit(kind, NULL_LABEL, end, _HandsMotion(tuple(plans)), side)

    def put_down(self, side: Side) -> None:
        """``side`` puts its object down (out and a pause, then maybe back to rest), moderate
        speed (null)."""
        u = _unit(
            np.array(
                [
                    self.rng.uniform(0.0, 1.0),
                    _OUT[side] * self.rng.uniform(0.2, 1.0),
                    -self.rng.uniform(0.2, 1.0),
                ]
            )
        )
        place = self._clip(self.pos[side] + u * self.rng.uniform(0.12, 0.28))
        v1 = self._speed(self.c.transition_peak_speed)
        out = self._move(place - self.pos[side], v1, 0.0, self._axis((1, 0.5, 0.7)) * 0.2)
        moves = [out]
        end = out.end + self._time(0.3)
        if self.rng.random() < 0.5:  # else the hand stays there for what comes next
            back = self._clip(self.rest_pos[side] + self.rng.normal(0.0, 0.02, 3))
            turn = self._turn(side, 1.0, 0.0, Rotation.from_rotvec(out.dr) * self._rot(side))
            v2 = self._speed(self.c.transition_peak_speed)
            moves.append(self._move(back - place, v2, end, turn))
            end = moves[-1].end + self._time(0.15)
        plans = [_STILL, _STILL]
        plans[side] = _HandPlan(tuple(moves))
        self._emit("put_down", NULL_LABEL, end, _HandsMotion(tuple(plans)), side)

    def place(self, side: Side) -> None:
        """``side`` carries what it grasped to a stack in front (its own side of the
        midline) at moderate speed, turns the wrist back and lets go (null)."""
        target = self._clip(
            np.array(
                [
                    self.s.rest_forward + self.rng.uniform(0.08, 0.2),
                    _OUT[side] * self.rng.uniform(0.05, 0.12),
                    self.s.rest_height + self.rng.uniform(-0.02, 0.08),
                ]
            )
        )
        v = self._speed(self.c.transition_peak_speed)
        turn = self._turn(side, self.rng.uniform(0.6, 1.0), 0.05)
        move = self._move(target - self.pos[side], v, 0.0, turn, self._shape(-0.1))
        plans = [_STILL, _STILL]
        plans[side] = _HandPlan((move,))
        end = move.end + self._time(self.rng.uniform(0.15, 0.35))
        self._emit("place", NULL_LABEL, end, _HandsMotion(tuple(plans)), side)

    # ---- building blocks (actions) ---------------------------------------------------

    def seek(self, side: Side) -> None:
        """``side`` reaches fast away from the other hand (seeking), then pauses to grasp
        (null)."""
        other = side.other
        p, q = self.pos[side], self.pos[other]
        lo_reach = self.c.reach_distance[0] + 0.01  # nominal reach clears the minimum
        distance = max(self._draw(self.c.reach_distance, self.s.reach_scale), lo_reach)
        gap = float(np.linalg.norm(p - q))
        for _ in range(24):
            u = _unit(
                np.array(
                    [
                        self.rng.uniform(0.1, 1.0),
                        _OUT[side] * self.rng.uniform(-0.1, 1.0),
                        self.rng.uniform(-0.6, 0.6),
                    ]
                )
            )
            target = self._clip(p + distance * u)
            reach = float(np.linalg.norm(target - p))
            # out for an object: forward or sideways, not toward the other hand
            if reach >= max(lo_reach, 0.75 * distance) and (
                np.linalg.norm(target - q) >= gap + 0.1 * reach
            ):
                break
        else:
            raise _Infeasible("seek")
        v = self._speed(self.c.reach_peak_speed)
        shape = self._shape(0.1)
        yaw = 0.6 * math.atan2(u[1], u[0]) - 0.6 * math.atan2(_OUT[side] * 0.3, 1.0)
        wrist = np.array([0.0, 0.0, yaw]) + self._axis((1.0, 0.6, 0.3)) * self._uniform(
            self.c.reach_wrist_turn
        )
        dp = target - p
        moves = [self._move(dp, v, 0.0, wrist, shape, angular_speed=6.0)]
        if self.rng.random() < 0.35:  # a small corrective submovement near the end
            fix = self._axis((1, 1, 1)) * self.rng.uniform(0.01, 0.03)
            main = self._move(dp - fix, v, 0.0, wrist, shape, angular_speed=6.0)
            corr = _Move(0.75 * main.duration, self.rng.uniform(0.25, 0.35), fix, np.zeros(3))
            moves = [main, corr]
        plans = [_STILL, _STILL]
        plans[side] = _HandPlan(tuple(moves))
        reach_end = max(m.end for m in moves)
        self._emit("seek", _seeking_label(side), reach_end, _HandsMotion(tuple(plans)), side)
        # the grasp pause is not a reach (SPEC: the hand "reaches out fast"): null
        pause = self._time(self._uniform(self.c.grasp_pause))
        self._emit("grasp", NULL_LABEL, pause, _HandsMotion((_STILL, _STILL)), side)

    def work(self, held: Side) -> None:
        """The other hand approaches ``held`` (null) and works on its object while ``held``
        stays still (``<held>_hand_fixed``): stir, twist or scrub, or discrete manipulation
        (:meth:`_discrete_work`)."""
        worker = held.other
        ph = self.pos[held]
        d = self._uniform(self.c.work_distance)
        for _ in range(24):
            u = _unit(
                np.array(
                    [
                        self.rng.uniform(-0.4, 0.4),
                        _OUT[worker] * self.rng.uniform(0.5, 1.0),
                        self.rng.uniform(-0.2, 0.9),
                    ]
                )
            )
            target = ph + d * u
            if np.all(target >= self.box_lo) and np.all(target <= self.box_hi):
                break
        else:
            raise _Infeasible("work")
        v = self._speed(self.c.transition_peak_speed)
        dr = self._turn(worker, self.rng.uniform(0.2, 0.5), self.rng.uniform(0.15, 0.5))
        approach = self._move(target - self.pos[worker], v, 0.0, dr)
        plans = [_STILL, _STILL]
        plans[worker] = _HandPlan((approach,))
        end = approach.end + self._time(0.2)
        self._emit("work_approach", NULL_LABEL, end, _HandsMotion(tuple(plans)), worker)

        if self.rng.random() < self.c.discrete_work_probability:
            self._discrete_work(held)
            return
        duration = self._time(self._uniform(self.c.work_duration))
        kind = str(self.rng.choice(["stir", "twist", "scrub"], p=self.s.work_mix))
        speed = self._speed(self.c.work_peak_speed)
        amp = self.s.amplitude_factor
        zero = np.zeros(3)
        if kind == "stir":
            radius = self._draw(self.c.stir_radius, amp)
            freq = min(max(speed / (2.0 * math.pi * radius), 0.6), 3.0)
            normal = _unit(np.array([self.rng.normal(0, 0.3), self.rng.normal(0, 0.3), 1.0]))
            e1 = _unit(np.cross(normal, self._axis((1, 1, 1))))
            e2 = np.cross(normal, e1) * self.rng.choice([-1.0, 1.0])
            pos_c, pos_s = radius * e1, radius * e2
            rot_c, rot_s = zero, normal * self.rng.uniform(0.08, 0.25)
        elif kind == "scrub":
            half = self._draw(self.c.scrub_amplitude, amp)
            freq = min(max(speed / (2.0 * math.pi * half), 0.8), 4.0)
            direction = self._axis((1.0, 1.0, 0.3))
            pos_c, pos_s = zero, half * direction
            rot_c, rot_s = zero, self._axis((1, 1, 1)) * self.rng.uniform(0.05, 0.15)
        else:  # twist: a cap / knob about a near-vertical axis
            angle = self._draw(self.c.twist_amplitude)
            omega = self._speed(self.c.twist_peak_speed)
            freq = min(max(omega / (2.0 * math.pi * angle), 0.4), 2.5)
            axis = _unit(np.array([self.rng.normal(0, 0.3), self.rng.normal(0, 0.3), 1.0]))
            pos_c, pos_s = zero, axis * self.rng.uniform(0.002, 0.006)
            rot_c, rot_s = zero, axis * angle
        fm_depth = self.rng.uniform(0.0, 0.12)  # frequency modulation: peak speed × (1 + this)
        osc = _Oscillation(
            duration=duration,
            ramp=min(max(self.rng.uniform(0.25, 0.5), 1.0 / freq), duration / 3.0),
            freq=freq / (1.0 + fm_depth),
            fm_depth=fm_depth,
            fm_freq=self.rng.uniform(0.1, 0.4),
            fm_phase=self.rng.uniform(0.0, 2.0 * math.pi),
            pos_c=pos_c,
            pos_s=pos_s,
            rot_c=rot_c,
            rot_s=rot_s,
        )
        plans = [_STILL, _STILL]
        plans[worker] = _HandPlan((), osc)
        self._emit(f"work_{kind}", _fixed_label(held), duration, _HandsMotion(tuple(plans)), held)

    def _discrete_work(self, held: Side) -> None:
        """Discrete manipulation of the held object (``<held>_hand_fixed`` throughout): the
        working hand makes 2-5 small moves to points within 6 cm of where it started
        (a lid, a button, a label), each possibly with a wrist flick that the next move
        undoes, with 0.1-0.5 s pauses between; the pauses are part of the work."""
        worker = held.other
        speed = self._speed(self.c.work_peak_speed)
        moves, t = [], 0.0
        offset, turned = np.zeros(3), np.zeros(3)
        for _ in range(int(self.rng.integers(2, 6))):
            target = self._axis((1.0, 1.0, 1.0)) * self.rng.uniform(0.0, 0.06)
            flick = np.zeros(3)
            if self.rng.random() < 0.5:
                flick = self._axis((0.3, 0.3, 1.0)) * self.rng.uniform(0.5, 1.2)
            dr = flick - turned  # undo the previous flick while making this one
            move = self._move(target - offset, speed, t, dr, min_duration=0.15, angular_speed=6.0)
            moves.append(move)
            offset, turned = target, flick
            t = move.end + self._time(self.rng.uniform(0.1, 0.5))
        plans = [_STILL, _STILL]
        plans[worker] = _HandPlan(tuple(moves))
        self._emit("work_discrete", _fixed_label(held), t, _HandsMotion(tuple(plans)), held)

    def handover(self, giver: Side) -> None:
        """Pass an object from ``giver`` to the other hand: fast approach with a long
        deceleration (the receiver moves less and no faster), brief contact, then a slower
        separation (all ``self_handover``)."""
        receiver = giver.other
        start = self.pos.copy()
        if np.linalg.norm(start[0] - start[1]) < 0.24:
            raise _Infeasible("handover")
        rho = self._uniform(self.c.handover_receiver_share)
        meet = start[giver] + (1.0 - rho) * (start[receiver] - start[giver])
        meet += [
            self.rng.uniform(0.0, 0.08),
            self.rng.normal(0.0, 0.02),
            self.rng.uniform(-0.03, 0.08),
        ]
        meet = self._clip(meet, 0.05)
        contact_d = self._uniform(self.c.handover_contact_distance)
        e = _unit(np.array([self.rng.normal(0, 0.15), 1.0, self.rng.normal(0, 0.15)]))
        contact = np.stack([meet + 0.5 * contact_d * _OUT[side] * e for side in SIDES])
        va = self._speed(self.c.handover_approach_speed)
        shapes = [self._shape(0.5, lo=0.3) for _ in SIDES]
        duration = [0.0, 0.0]
        for side, v in ((giver, va), (receiver, 0.9 * va)):
            d = float(np.linalg.norm(contact[side] - start[side]))
            duration[side] = max(d * _beta_peak(*shapes[side]) / v, 0.3)
        duration[receiver] = max(duration[receiver], duration[giver] * self.rng.uniform(0.8, 1.0))
        t_contact = max(duration)
        hold = self._time(self._uniform(self.c.handover_hold))
        shift = self._axis((1, 1, 1)) * self.rng.uniform(0.003, 0.012)  # object changes hands
        ratio = self._uniform(self.c.handover_separation_ratio)
        targets = [np.zeros(3), np.zeros(3)]
        targets[giver] = self._clip(self.rest_pos[giver] + self.rng.normal(0.0, 0.02, 3))
        targets[receiver] = self._work_point(receiver)
        targets[receiver][1] += _OUT[receiver] * self.rng.uniform(0.0, 0.08)
        plans = []
        for side in SIDES:
            lag = self.rng.uniform(0.0, 0.04) if side == receiver else 0.0
            wrist = self._axis((1.0, 0.6, 0.6)) * self.rng.uniform(0.1, 0.45)
            dp = contact[side] - start[side]
            begin = max(0.0, t_contact - duration[side] - lag)
            approach = _Move(begin, duration[side], dp, wrist, *shapes[side])
            approach_speed = float(np.linalg.norm(dp)) * _beta_peak(*shapes[side]) / duration[side]
            turned = Rotation.from_rotvec(wrist) * self._rot(side)
            back = self._turn(side, self.rng.uniform(0.5, 1.0), 0.05, turned)
            sep = self._move(
                targets[side] - contact[side] - shift,
                max(ratio * approach_speed, 0.08),
                t_contact + hold + self.rng.uniform(0.0, 0.06),
                back,
                self._shape(-0.2),
                min_duration=0.4,
                angular_speed=2.0,
            )
            hold_move = _Move(t_contact, max(hold, 0.05), shift, np.zeros(3))
            plans.append(_HandPlan((approach, hold_move, sep)))
        end = max(p.end for p in plans) + self._time(0.1)
        self._emit("handover", _HANDOVER, end, _HandsMotion(tuple(plans)), giver)

    def grasp(self) -> float:
        """Both hands move (wide, then inward) onto a big object in front (null).
        Returns the object width (m)."""
        centre = np.array(
            [
                self.s.rest_forward + self.rng.uniform(0.06, 0.2),
                self.rng.uniform(-0.08, 0.08),
                self.s.rest_height + self.rng.uniform(-0.05, 0.12),
            ]
        )
        width = self._uniform(self.c.object_width)
        yaw = self.rng.uniform(-0.25, 0.25)
        y_hat = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        plans = []
        for side in SIDES:
            grip = centre + 0.5 * width * _OUT[side] * y_hat
            via = grip + _OUT[side] * y_hat * self.rng.uniform(0.05, 0.1)
            via += [-self.rng.uniform(0.0, 0.05), 0.0, self.rng.uniform(0.0, 0.04)]
            grip_rot = (
                Rotation.from_rotvec([0.0, 0.0, yaw])
                * Rotation.from_rotvec(self._axis((1, 1, 1)) * self.rng.uniform(0.0, 0.12))
                * Rotation.from_rotvec([-_OUT[side] * math.pi / 2, 0.0, 0.0])
            )
            turn = (grip_rot * self._rot(side).inv()).as_rotvec()
            v = self._speed(self.c.transition_peak_speed)
            first = self._move(via - self.pos[side], v, self.rng.uniform(0.0, 0.15), turn)
            second = self._move(
                grip - via,
                self.rng.uniform(0.2, 0.35),
                first.start + first.duration * self.rng.uniform(0.7, 0.9),
                shape=self._shape(-0.1),
            )
            plans.append(_HandPlan((first, second)))
        end = max(p.end for p in plans) + self._time(self.rng.uniform(0.1, 0.3))
        self._emit("grasp", NULL_LABEL, end, _HandsMotion(tuple(plans)))
        return width

    def carry(self, width: float) -> None:
        """Both hands carry / lift / turn the grasped object as one rigid body
        (``fixed_offset``): 1-3 overlapping submovements of the object."""
        lo, hi = self.c.carry_moves
        n_moves = int(self.rng.integers(lo, hi + 1))
        directions = np.array(
            [[0, 0, 1], [0, 0, -1], [0, 1, 0], [0, -1, 0], [1, 0, 0], [-1, 0, 0]], dtype=float
        )
        centre = self.pos.mean(axis=0)
        arms = self.pos - centre
        turned = np.zeros(3)
        moves: list[_Move] = []
        t0 = 0.0
        for _ in range(n_moves):
            base = directions[self.rng.choice(6, p=[0.25, 0.15, 0.2, 0.2, 0.1, 0.1])]
            direction = _unit(base + self.rng.normal(0.0, 0.35, 3))
            length = self._draw(self.c.carry_distance, self.s.reach_scale * self.s.amplitude_factor)
            angle = self._draw(self.c.carry_rotation, self.s.amplitude_factor)
            # the turn adds at most 35 % of the centre's speed, so both hands move alike
            angle = min(angle, 0.35 * length / (0.5 * width)) * self.rng.choice([-1.0, 1.0])
            axis = _unit(np.array([self.rng.normal(0, 0.3), self.rng.normal(0, 0.4), 1.0]))
            for flip in (1.0, -1.0, 0.6, -0.6):  # stay in the workspace: reverse or shorten
                dc, dr = flip * length * direction, flip * angle * axis
                ends = centre + dc + Rotation.from_rotvec(turned + dr).apply(arms)
                if np.all(ends >= self.box_lo) and np.all(ends <= self.box_hi):
                    break
            else:
                continue
            v = self._speed(self.c.carry_peak_speed)
            move = self._move(dc, v, t0, dr, min_duration=0.6)
            moves.append(move)
            centre, turned = centre + dc, turned + dr
            t0 = move.start + move.duration * self.rng.uniform(0.55, 0.9)
        if not moves:
            raise _Infeasible("carry")
        end = max(m.end for m in moves) + 0.05

        def moved_enough(pos: np.ndarray) -> bool:
            centre = pos.mean(axis=1)
            return float(np.max(np.linalg.norm(centre - centre[0], axis=1))) >= 0.06

        motion = _RigidMotion(tuple(moves))
        self._emit("carry", _FIXED, end, motion, check=moved_enough)

    def release(self) -> None:
        """Both hands let go of the big object (outward) and return to rest (null)."""
        plans = []
        y_hat = _unit(self.pos[Side.LEFT] - self.pos[Side.RIGHT])
        for side in SIDES:
            out = y_hat * _OUT[side] * self.rng.uniform(0.05, 0.12)
            out += [-self.rng.uniform(0.0, 0.04), 0.0, self.rng.uniform(-0.02, 0.03)]
            out = self._clip(self.pos[side] + out) - self.pos[side]
            first = self._move(out, self.rng.uniform(0.2, 0.4), self.rng.uniform(0.0, 0.1))
            home = self._clip(self.rest_pos[side] + self.rng.normal(0.0, 0.02, 3))
            dr = self._turn(side, self.rng.uniform(0.7, 1.0), 0.05)
            second = self._move(
                home - self.pos[side] - out,
                self._speed(self.c.transition_peak_speed),
                first.start + first.duration * self.rng.uniform(0.5, 0.8),
                dr,
            )
            plans.append(_HandPlan((first, second)))
        end = max(p.end for p in plans) + self._time(0.15)
        self._emit("release", NULL_LABEL, end, _HandsMotion(tuple(plans)))

    # ---- macros and the grammar ------------------------------------------------------

    def _side_weight(self, side: Side) -> float:
        """2 × P(``side`` is the active hand): 2·dominant_bias for the dominant hand."""
        bias = self.s.dominant_bias
        return 2.0 * (bias if side == self.s.dominant else 1.0 - bias)

    def _targets(self) -> dict[str, float]:
        """Target time shares: ``null_share`` for null, the rest split equally between the
        six action labels, except that each one-hand pair (seeking, hand-fixed) is split by
        a tempered handedness, ``0.5 + (dominant_bias - 0.5) / 4`` for the dominant hand
        being the active one: the balancing keeps the dominant hand doing most of the work
        without starving the other hand's classes."""
        a = (1.0 - self.c.null_share) / (len(ACTION_LABELS) - 1)
        out = {NULL_LABEL: self.c.null_share, _FIXED: a, _HANDOVER: a}
        tempered = 0.5 + (self.s.dominant_bias - 0.5) / 4.0
        for side in SIDES:
            active = tempered if side == self.s.dominant else 1.0 - tempered
            out[_seeking_label(side)] = 2.0 * a * active
            out[_fixed_label(side)] = 2.0 * a * (1.0 - active)  # the fixed hand is passive
        return out

    def _balance(self, labels: tuple[str, ...]) -> float:
        """Weight factor (1 = no change) favouring macros whose action ``labels`` are below
        their target share (:meth:`_targets`) of the action (non-null) time so far, with
        ``balance_strength`` the exponent. Null transitions are not balanced."""
        action_time = sum(v for lb, v in self.label_time.items() if lb != NULL_LABEL)
        if self.c.balance_strength == 0.0 or action_time < 5.0:
            return 1.0
        target = sum(self.targets[lb] for lb in labels) / (1.0 - self.targets[NULL_LABEL])
        share = sum(self.label_time[lb] for lb in labels) / action_time
        ratio = (target + 0.01) / (share + 0.01)
        return float(min(max(ratio, 0.25), 4.0) ** self.c.balance_strength)

    def _fetch(self, side: Side) -> None:
        """Reach for an object (seeking) and bring it to the work area (null)."""
        self._attempt(self.seek, side)
        self._attempt(self.bring_back, side)
        self.holding = side

    def _fetch_pass(self, side: Side) -> None:
        """Reach for an object (seeking) and pass it straight to the other hand."""
        self._attempt(self.seek, side)
        self._attempt(self.handover, side)
        self.holding = side.other

    def _fetch_tool(self, held: Side) -> None:
        """While ``held`` holds its object, the other hand reaches for a tool (seeking)
        and then works on the held object (``<held>_hand_fixed``)."""
        self._attempt(self.seek, held.other)
        self._attempt(self.work, held)

    def _work_free(self, held: Side) -> None:
        """Take hold of an object on the table (null) and work on it with the other hand."""
        self._attempt(self.bring_back, held, "reach_object")
        self._attempt(self.work, held)
        self.holding = held

    def _carry(self) -> None:
        """Grasp a big object with both hands, carry it (fixed_offset), release it."""
        snap = self._snapshot()
        for _ in range(_ATTEMPTS):
            try:
                width = self.grasp()
                self.carry(width)
                break
            except _Infeasible:
                self._restore(snap)
        else:
            raise _Infeasible("carry")
        self._attempt(self.release)

    def _handover(self, giver: Side) -> None:
        """Pass the held object to the other hand (first moving apart if too close)."""
        if np.linalg.norm(self.pos[0] - self.pos[1]) < 0.25:
            self._attempt(self.rest)
        self._attempt(self.handover, giver)
        self.holding = giver.other

    def _stack(self, side: Side) -> None:
        """Stack things (the paper's cups task): 2-4 rounds of reach (seeking) and place
        (null), the hands taking turns by handedness."""
        for k in range(int(self.rng.integers(2, 5))):
            if k > 0 and self.rng.random() > self._side_weight(side) / 2.0:
                side = side.other
            self._attempt(self.seek, side)
            self._attempt(self.place, side)

    def _put_down(self, side: Side) -> None:
        self._attempt(self.put_down, side)
        self.holding = None

    def _idle_macro(self) -> None:
        self._attempt(self.idle)

    def _independent_macro(self) -> None:
        self._attempt(self.independent)

    def _choose(self) -> Callable[[], None]:
        """Sample the next macro from the Markov chain (state: which hand holds an object).

        One-hand macros are weighted by the active hand (:meth:`_side_weight`: the dominant
        hand seeks, works and gives with ``dominant_bias``) and by :meth:`_balance`.
        """
        c, bal, sw = self.c, self._balance, self._side_weight
        h = self.holding
        options: list[tuple[float, Callable[[], None]]]
        if h is None:
            options = [
                (c.weight_carry * bal((_FIXED,)), self._carry),
                (c.weight_idle, self._idle_macro),
                (c.weight_independent, self._independent_macro),
            ]
            for side in SIDES:
                seek = _seeking_label(side)
                options += [
                    (c.weight_fetch * sw(side) * bal((seek,)), partial(self._fetch, side)),
                    (
                        c.weight_fetch_pass
                        * sw(side)
                        * math.sqrt(bal((seek,)) * bal((_HANDOVER,))),
                        partial(self._fetch_pass, side),
                    ),
                    (
                        c.weight_work_free * sw(side.other) * bal((_fixed_label(side),)),
                        partial(self._work_free, side),
                    ),
                    (c.weight_stack * sw(side) * bal((seek,)), partial(self._stack, side)),
                ]
        else:
            other = h.other  # the free hand: it works or seeks, or h gives
            options = [
                (
                    c.weight_work_held * sw(other) * bal((_fixed_label(h),)),
                    partial(self._attempt, self.work, h),
                ),
                (
                    c.weight_fetch_tool
                    * sw(other)
                    * math.sqrt(bal((_seeking_label(other),)) * bal((_fixed_label(h),))),
                    partial(self._fetch_tool, h),
                ),
                (c.weight_handover * sw(h) * bal((_HANDOVER,)), partial(self._handover, h)),
                (c.weight_put_down * (1.0 + 2.0 * self.hold_count), partial(self._put_down, h)),
            ]
        weights = np.array([w for w, _ in options], dtype=float)
        if weights.sum() <= 0.0:
            return self._idle_macro
        i = int(self.rng.choice(len(options), p=weights / weights.sum()))
        return options[i][1]

    def run(self, duration: float) -> list[_Segment]:
        """Chain macros until ``duration`` (s) is covered."""
        while self.t < duration:
            macro = self._choose()
            snap = self._snapshot()
            try:
                macro()
            except _Infeasible:
                self._restore(snap)
                try:
                    self._attempt(self.rest)
                except _Infeasible:
                    self.idle()
            # macros since an object was picked up: putting it down gets ever more likely
            self.hold_count = 0 if self.holding is None else self.hold_count + 1
            if self.rng.random() < self.c.pause_probability:  # the operator pauses
                snap = self._snapshot()
                try:
                    if self.holding is None and self.rng.random() < 0.3:
                        self._attempt(self.independent)
                    else:
                        self._attempt(self.idle)
                except _Infeasible:
                    self._restore(snap)
        return self.segments


# --------------------------------------------------------------------------------------
# Public generator


def _check_seed(seed: object) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def _check_positive(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not (v > 0.0 and math.isfinite(v)):
        raise ConfigError(f"{name} must be a positive finite number, got {value!r}")
    return v


class SimulatedOperator:
    """A simulated person (``style``) performing a random task sequence (``seed``).

    Output is a deterministic function of (style, seed, config, call arguments): the motion
    plan, the noise, the timestamp jitter and the dropped samples each use their own random
    stream derived from ``seed``, so e.g. changing ``jitter`` never changes the motion, and a
    longer ``duration`` extends a shorter one (same prefix).
    """

    def __init__(
        self, style: OperatorStyle, seed: int, config: GeneratorConfig | None = None
    ) -> None:
        if not isinstance(style, OperatorStyle):
            raise ConfigError(f"style must be an OperatorStyle, got {type(style)!r}")
        if config is not None and not isinstance(config, GeneratorConfig):
            raise ConfigError(f"config must be a GeneratorConfig, got {type(config)!r}")
        self.style = style
        self.seed = _check_seed(seed)
        self.config = config if config is not None else GeneratorConfig()

    def _rng(self, stream: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([self.seed, stream]))

    def _segments(self, duration: float) -> list[_Segment]:
        return _Planner(self.style, self.config, self._rng(0)).run(duration)

    def plan(self, duration: float) -> tuple[SegmentInfo, ...]:
        """The building blocks covering ``[0, duration]`` (s), as :meth:`generate` uses
        them (the last one may extend past ``duration``)."""
        duration = _check_positive("duration", duration)
        return tuple(
            SegmentInfo(s.kind, s.label, s.start, s.start + s.duration, s.active)
            for s in self._segments(duration)
        )

    def generate(
        self,
        duration: float,
        rate_hz: float = 100.0,
        jitter: float = 0.0,
        drop_probability: float = 0.0,
    ) -> HandTrajectory:
        """Sample ``duration`` seconds of labelled two-hand motion.

        Args:
            duration: length (s); samples at ``i / rate_hz`` for ``0 <= i / rate_hz <=
                duration``.
            rate_hz: nominal sampling rate (Hz).
            jitter: timestamp noise, std as a fraction of the period (Gaussian, clipped to
                ±0.45 periods so ``t`` stays strictly increasing; times clipped to
                ``[0, duration]``); poses are evaluated at the jittered times. In [0, 0.5).
            drop_probability: each sample is independently left out with this probability
                (in [0, 1)); at least one sample is always kept.

        Returns:
            A :class:`HandTrajectory` (positions m, quaternions x, y, z, w with no sign
            flips between samples) whose ``labels`` hold one ACTION_LABELS string per
            sample.
        """
        duration = _check_positive("duration", duration)
        t = _sample_times(duration, rate_hz, jitter, drop_probability, self._rng)
        segments = self._segments(float(t[-1]) + 1e-9)
        return _sample(segments, t, PersonNoise(self.style, self.config, self._rng(1)))


def _sample_times(
    duration: float,
    rate_hz: float,
    jitter: float,
    drop_probability: float,
    rng: Callable[[int], np.random.Generator],
) -> np.ndarray:
    """Sample times [s] on ``[0, duration]`` at ``rate_hz``, jittered and thinned with
    the random streams 2 and 3 of ``rng`` (see :meth:`SimulatedOperator.generate`)."""
    rate = _check_positive("rate_hz", rate_hz)
    jitter = float(jitter)
    if not 0.0 <= jitter < 0.5:
        raise ConfigError(f"jitter must be in [0, 0.5) (fraction of a period), got {jitter!r}")
    drop = float(drop_probability)
    if not 0.0 <= drop < 1.0:
        raise ConfigError(f"drop_probability must be in [0, 1), got {drop_probability!r}")
    # at most MAX_TICKS samples: a 1e308 s request is refused, not overflowed
    n = tick_count(duration, 1.0 / rate, lambda problem: ConfigError(f"duration: {problem}"))
    t = np.arange(n) / rate
    if jitter > 0.0:
        noise = rng(2).normal(0.0, jitter, n)
        t = np.clip(t + np.clip(noise, -0.45, 0.45) / rate, 0.0, duration)
    if drop > 0.0:
        keep = rng(3).random(n) >= drop
        if not keep.any():
            keep[0] = True
        t = t[keep]
    return t


def _sample(segments: Sequence[_Segment], t: np.ndarray, noise: PersonNoise) -> HandTrajectory:
    """The labelled trajectory of ``segments`` at times ``t`` with tremor and drift."""
    starts = np.array([s.start for s in segments])
    index = np.searchsorted(starts, t, side="right") - 1
    position = np.empty((t.shape[0], 2, 3))
    quat = np.empty((t.shape[0], 2, 4))
    labels: list[str] = [NULL_LABEL] * t.shape[0]
    bounds = np.searchsorted(index, np.arange(len(segments) + 1), side="left")
    for k, seg in enumerate(segments):
        lo, hi = int(bounds[k]), int(bounds[k + 1])
        if hi <= lo:
            continue
        position[lo:hi], quat[lo:hi] = seg.evaluate(t[lo:hi] - seg.start)
        labels[lo:hi] = [seg.label] * (hi - lo)
    dp, dr = noise.evaluate(t)
    position += dp
    for side in SIDES:
        rot = Rotation.from_rotvec(dr[:, side]) * Rotation.from_quat(quat[:, side])
        q = rot.as_quat()
        # no sign flips: keep every quaternion in the previous one's hemisphere
        flip = np.concatenate([[q[0, 3] < 0.0], np.sum(q[1:] * q[:-1], axis=1) < 0.0])
        sign = np.where(np.cumsum(flip) % 2 == 1, -1.0, 1.0)
        quat[:, side] = q * sign[:, None]
    return HandTrajectory.from_arrays(t, position, quat, labels)


class SimulatedOperatorSource(ReplaySource):
    """A :class:`~qp_bimanual.hands.HandSource` replaying one simulated operator: the
    trajectory is generated once at construction and replayed by
    :class:`~qp_bimanual.input.sources.ReplaySource` (zero-order hold; frames carry the
    ground-truth label). The operator's style is drawn from ``seed`` unless given.
    ``max_sample_age`` defaults to no staleness check (the generator's own dropped
    samples are short gaps)."""

    def __init__(
        self,
        duration: float,
        seed: int,
        rate_hz: float = 100.0,
        config: GeneratorConfig | None = None,
        style: OperatorStyle | None = None,
        max_sample_age: float = math.inf,
    ) -> None:
        seed = _check_seed(seed)
        config = config if config is not None else GeneratorConfig()
        if style is None:
            style = OperatorStyle.sample(np.random.default_rng([seed, 99]), config)
        self.operator = SimulatedOperator(style, seed, config)
        super().__init__(self.operator.generate(duration, rate_hz), max_sample_age)

    @property
    def style(self) -> OperatorStyle:
        return self.operator.style


def generate_dataset(
    out_dir: str | os.PathLike[str],
    operators: int,
    minutes: float,
    seed: int,
    rate_hz: float = 100.0,
    config: GeneratorConfig | None = None,
    jitter: float = 0.0,
    drop_probability: float = 0.0,
) -> list[Path]:
    """Write one labelled CSV per simulated operator plus :data:`MANIFEST_NAME`.

    Operator ``i`` (``operator_000.csv``, ...) gets a style drawn from
    ``SeedSequence([seed, i])`` and a motion seed derived from the same sequence, and
    ``minutes`` of motion at ``rate_hz`` (SPEC section 9 columns and a ``label`` column),
    with ``jitter`` and ``drop_probability`` as in :meth:`SimulatedOperator.generate`. The
    JSON manifest records the generator config, and per operator: id, file, seed, style
    parameters, duration (s), rate (Hz), sample count and class counts; plus the totals.

    Returns:
        The CSV paths, in operator order (the manifest is ``out_dir / MANIFEST_NAME``).
    """
    config = config if config is not None else GeneratorConfig()

    def draw(rng, motion_seed, duration, rate, jitter, drop):
        style = OperatorStyle.sample(rng, config)
        trajectory = SimulatedOperator(style, motion_seed, config).generate(
            duration, rate, jitter, drop
        )
        return style.to_dict(), trajectory

    header = {"family": "A", "generator": "qp_bimanual.input.simulated_operator",
              "config": asdict(config)}  # fmt: skip
    return write_operator_dataset(
        out_dir, operators, minutes, seed, rate_hz, jitter, drop_probability, draw, header
    )
