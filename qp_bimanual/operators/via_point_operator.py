"""Simulated operators, family B: minimum-jerk via-point motion and an activity script.

An independent second generator of labelled two-hand motion (SPEC sections 2, 3, 9) for
training and judging the action classifier. It shares no motion code with family A
(:mod:`qp_bimanual.operators.submovement_operator`); only the label vocabulary, the hand
indices and the trajectory file format are common.

Motion model
------------
* **Via-point minimum jerk** (Flash & Hogan 1985). A movement through points x_0..x_K at
  knot times t_0 < ... < t_K minimises ∫‖d³x/dt³‖² dt, starting and ending at rest
  (ẋ = ẍ = 0). The Euler–Lagrange equation x⁽⁶⁾ = 0 makes it a quintic per segment; at an
  interior via point only the position is imposed, so derivatives 1–4 are continuous and
  the hand passes the via point with non-zero velocity (:class:`MinJerkPath`). With K = 1
  it is x_0 + (x_1 − x_0)(10τ³ − 15τ⁴ + 6τ⁵), peak speed 1.875·D/T. Knots are spaced by
  chord length (Flash & Hogan also optimise them; chord spacing is close and cheap).
* **Orientation**: rotation vector relative to the start orientation, splined with the
  same machinery, R(t) = R_0·exp(r(t)); for a single rotation r(t) = s(t)·log(R_0⁻¹R_1),
  i.e. a slerp with minimum-jerk timing s(t).
* **Durations** (Fitts 1954): MT = (a + b·log2(2D/W + 1)) / tempo with per-operator a, b
  and tempo, then clipped so the peak speed 1.875·D/MT lies in the movement's range.
* **Signal-dependent noise** (Harris & Wolpert 1998; Schmidt et al. 1979): every via point
  and end point of a segment of length D and duration T misses by e ~ N(0, Σ) with
  σ_along = σ_0 + k·D/T and σ_across = ρ·σ_along (ellipses elongated along the movement,
  Gordon et al. 1994), |e| ≤ D/4. The end error is removed by a superposed corrective
  submovement (Meyer et al. 1988): a minimum-jerk displacement −e starting one reaction
  time after the peak-velocity point of the last segment (t_0 + T/2 + RT for a single
  segment), lasting a Fitts time for |e|. Orientations carry no end error.
* **Bimanual coupling** (Kelso, Southard & Goodman 1979): hands that move together share
  one duration, the longer of their two Fitts times, and start and end within a few tens
  of ms (independent |N(0, σ_c)| onset lags and N(0, σ_c) duration changes).
* **Noise**, a function of time, added to every sample: tremor Σ_k a_k sin(2πf_k t + φ_k)
  in 3-D with six components in a 1.5 Hz band around the operator's tremor frequency
  (physiological 8–12 Hz; essential-tremor-like 4–8 Hz for a minority), scaled to the
  operator's RMS amplitude; slow postural drift (three components at 0.02–0.2 Hz);
  orientation tremor and drift of RMS angle (amplitude / lever arm). Operators drawn as
  "still" have exactly zero noise, as a tracker on a resting hand or a robot gives.

Task grammar (a hierarchical activity script, not a Markov chain)
------------------------------------------------------------------
Session → activities → phases → movements. Before each activity a quota scheduler compares
the time so far of every label with its target share (null ≈ 30 %, the rest split equally,
one-hand roles split ``dominant_share`` : 1 − ``dominant_share`` between the dominant and
the other hand) and draws the next label with probability ∝ deficit². The label selects
an activity script:

=====================  ==============================================================
label                  activity (phases; only the starred phase carries the label)
=====================  ==============================================================
``fixed_offset``       carry / lift / turn a box: both hands approach, grasp, *carry
                       the rigid object along a via-point path (1–3 legs)*, release
``<h>_hand_fixed``     open a jar (twist, pull the lid), stir, wipe, pour, careful work:
                       hands into position, *hand h holds still while the other hand
                       works near it*, the worker withdraws
``self_handover``      pass an object: hands apart, *come together fast, ease up (a via
                       point passed at a slow imposed velocity), meet, move apart at
                       moderate speed*
``<h>_hand_seeking``   reach for an object: *hand h reaches out fast, the other still*,
                       grasp, then either return (retrieve) or go on into a jar /
                       handover activity with the fetched object
``null``               idle (with small fidgets) or uncorrelated independent motion;
                       every approach, grasp, release and withdrawal above
=====================  ==============================================================

Left-handed operators are drawn with probability 0.3, oversampled relative to the ≈10 %
population share (Papadatou-Pastou et al. 2020) so the classifier sees enough of them; the
dominant hand does ``dominant_share`` of the seeking and of the one-hand work.

Configuration (:class:`ViaPointConfig`, population ranges; units in the field names)
------------------------------------------------------------------------------------
====================================  ===============  ====================================
field                                 default          source / reason
====================================  ===============  ====================================
``fitts_a_s``, ``fitts_b_s_per_bit``  0.05–0.25 s,     Fitts 1954; MacKenzie 1992 review of
                                      0.06–0.16 s/bit  intercepts and slopes (0.4–1 s reaches)
``tempo``                             ×0.5–×2          invariance range (brief), log-uniform
``target_width_m``                    0.01–0.06 m      object / grasp tolerance (design)
``reach_peak_speed_m_s``              0.3–1.8 m/s      human reaching peak speeds (Morasso
                                                       1981; Atkeson & Hollerbach 1985)
``seek_distance_m``                   0.15–0.6 m       invariance range (brief); arm reach
``seek_peak_speed_m_s``               0.4–1.6 m/s      fast reaches, 1.875·D/T (Flash &
                                                       Hogan 1985)
``reaction_time_s``                   0.15–0.30 s      visual feedback delay (Keele & Posner
                                                       1968; Carlton 1981)
``sdn_base_m``, ``sdn_speed_s``       0.5–3 mm,        Schmidt et al. 1979, W_e = a + k·D/T,
                                      1–6 ms           k ≈ 2.3 ms; Harris & Wolpert 1998
``sdn_across_ratio``                  0.6              Gordon, Ghilardi & Ghez 1994
``coupling_lag_s``                    5–40 ms          Kelso, Southard & Goodman 1979
``tremor_rms_m``                      0–4 mm RMS       physiological tremor is sub-mm (Elble
                                                       & Koller 1990); the upper part stands
                                                       for tracker jitter and pathological
                                                       tremor (invariance range, brief)
``tremor_band_hz``                    8–12 Hz          Elble & Koller 1990
``essential_band_hz``, share          4–8 Hz, 0.1      Deuschl, Bain & Brin 1998 consensus
``still_operator_share``              0.15             exactly still hands (brief)
``drift_rms_m``, ``drift_band_hz``    0–3 mm,          slow postural drift (design choice)
                                      0.02–0.2 Hz
``tremor_lever_m``                    0.15–0.3 m       angle = amplitude / lever (design)
``separation_m``                      0.1–0.6 m        invariance range (brief)
``work_speed_m_s``                    0.03–0.5 m/s     invariance range (brief), peak speed
``left_handed_share``                 0.3              oversampled (population ≈ 0.1)
====================================  ===============  ====================================

The remaining fields (carry, handover, dwell and idle ranges) are design choices stated
at the field. Everything random flows from one seed: ``ViaPointOperator(style, seed)`` is
deterministic, and :func:`generate_dataset_b` draws operator i's style from
``SeedSequence([seed, i])``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from qp_bimanual.actions import ACTION_LABELS, NULL_LABEL
from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.input.trajectory_file import HandTrajectory
from qp_bimanual.operators.dataset import (  # noqa: F401  (re-exported)
    MANIFEST_NAME,
    class_counts,
    sample_times,
    write_family_dataset,
)

MIN_JERK_PEAK = 1.875
"""Peak speed of a rest-to-rest minimum-jerk movement, in units of D/T."""
FAMILY = "B"
GENERATOR = "via_point"

FIXED_OFFSET = "fixed_offset"
SELF_HANDOVER = "self_handover"
HAND_FIXED: dict[Side, str] = {side: f"{side.label}_hand_fixed" for side in SIDES}
"""``<side>_hand_fixed``: that hand holds still while the other one works."""
HAND_SEEKING: dict[Side, str] = {side: f"{side.label}_hand_seeking" for side in SIDES}
"""``<side>_hand_seeking``: that hand reaches out fast while the other one is still."""
assert set(HAND_FIXED.values()) | set(HAND_SEEKING.values()) <= set(ACTION_LABELS)

_Y_SIGN: dict[Side, float] = {Side.LEFT: 1.0, Side.RIGHT: -1.0}  # +y is left
_Z = np.array([0.0, 0.0, 1.0])
_MIN_SEPARATION_M = 0.08  # hands never come closer than this while one works near the other
_WORK_VARIANTS = ("twist", "pull", "stir", "wipe", "pour", "careful")


# --------------------------------------------------------------------------------------
# Configuration


def _rng(lo: float, hi: float, domain: tuple[float, float]) -> tuple[float, float]:
    """Default for a (lo, hi) range field; ``domain`` bounds both ends (validation)."""
    return field(default=(lo, hi), metadata={"domain": domain, "range": True})


def _num(value: float, domain: tuple[float, float]) -> float:
    return field(default=value, metadata={"domain": domain, "range": False})


@dataclass(frozen=True)
class ViaPointConfig:
    """Population ranges of family B (module docstring: table with sources).

    Every ``(lo, hi)`` range is sampled uniformly per operator or per episode (tempo
    log-uniformly). Units are in the names: ``_m`` metres, ``_s`` seconds, ``_m_s`` m/s,
    ``_hz`` Hz, ``_rad`` radians; shares are probabilities.
    """

    # population / style
    left_handed_share: float = _num(0.3, (0.0, 1.0))
    dominant_share: float = _num(0.65, (0.5, 1.0))  # one-hand roles done by the dominant hand
    tempo: tuple[float, float] = _rng(0.5, 2.0, (0.1, 10.0))  # × speed, ÷ durations
    fitts_a_s: tuple[float, float] = _rng(0.05, 0.25, (0.0, 1.0))
    fitts_b_s_per_bit: tuple[float, float] = _rng(0.06, 0.16, (0.01, 1.0))
    target_width_m: tuple[float, float] = _rng(0.01, 0.06, (0.001, 0.5))
    reaction_time_s: tuple[float, float] = _rng(0.15, 0.30, (0.05, 1.0))
    sdn_base_m: tuple[float, float] = _rng(0.0005, 0.003, (0.0, 0.05))
    sdn_speed_s: tuple[float, float] = _rng(0.001, 0.006, (0.0, 0.1))
    sdn_across_ratio: float = _num(0.6, (0.0, 2.0))
    coupling_lag_s: tuple[float, float] = _rng(0.005, 0.04, (0.0, 0.3))
    still_operator_share: float = _num(0.15, (0.0, 1.0))
    tremor_rms_m: tuple[float, float] = _rng(0.0, 0.004, (0.0, 0.05))
    tremor_band_hz: tuple[float, float] = _rng(8.0, 12.0, (0.5, 40.0))
    essential_tremor_share: float = _num(0.1, (0.0, 1.0))
    essential_band_hz: tuple[float, float] = _rng(4.0, 8.0, (0.5, 40.0))
    tremor_lever_m: tuple[float, float] = _rng(0.15, 0.3, (0.01, 2.0))
    drift_rms_m: tuple[float, float] = _rng(0.0, 0.003, (0.0, 0.05))
    drift_band_hz: tuple[float, float] = _rng(0.02, 0.2, (0.001, 2.0))
    body_scale: tuple[float, float] = _rng(0.9, 1.15, (0.5, 2.0))  # workspace size
    rest_height_m: tuple[float, float] = _rng(0.95, 1.10, (0.0, 3.0))  # tracking-frame z
    rest_forward_m: tuple[float, float] = _rng(0.28, 0.40, (0.0, 1.5))
    rest_separation_m: tuple[float, float] = _rng(0.25, 0.45, (0.05, 1.5))
    rest_roll_rad: tuple[float, float] = _rng(0.1, 0.6, (-math.pi, math.pi))  # palms inward
    # movements and activities
    reach_peak_speed_m_s: tuple[float, float] = _rng(0.3, 1.8, (0.01, 5.0))
    seek_distance_m: tuple[float, float] = _rng(0.15, 0.6, (0.02, 1.5))
    seek_peak_speed_m_s: tuple[float, float] = _rng(0.4, 1.6, (0.01, 5.0))
    separation_m: tuple[float, float] = _rng(0.1, 0.6, (0.05, 1.5))  # hold / carry / work
    work_speed_m_s: tuple[float, float] = _rng(0.03, 0.5, (0.001, 3.0))
    work_duration_s: tuple[float, float] = _rng(1.2, 3.0, (0.2, 60.0))  # at tempo 1
    carry_distance_m: tuple[float, float] = _rng(0.15, 0.45, (0.1, 1.5))
    carry_lift_m: tuple[float, float] = _rng(0.03, 0.2, (0.0, 1.0))
    carry_turn_rad: tuple[float, float] = _rng(0.0, 1.0, (0.0, math.pi))
    carry_peak_speed_m_s: tuple[float, float] = _rng(0.15, 0.6, (0.01, 5.0))
    handover_separation_m: tuple[float, float] = _rng(0.3, 0.6, (0.15, 1.5))
    handover_contact_m: tuple[float, float] = _rng(0.03, 0.12, (0.0, 0.3))
    handover_ease_m: tuple[float, float] = _rng(0.04, 0.10, (0.0, 0.3))
    handover_ease_speed_m_s: tuple[float, float] = _rng(0.1, 0.3, (0.01, 2.0))
    handover_approach_speed_m_s: tuple[float, float] = _rng(0.6, 1.5, (0.01, 5.0))
    handover_apart_speed_m_s: tuple[float, float] = _rng(0.25, 0.7, (0.01, 5.0))
    handover_contact_s: tuple[float, float] = _rng(0.15, 0.6, (0.0, 5.0))
    grasp_dwell_s: tuple[float, float] = _rng(0.1, 0.35, (0.0, 5.0))
    idle_s: tuple[float, float] = _rng(0.8, 3.0, (0.1, 60.0))
    independent_s: tuple[float, float] = _rng(2.0, 4.5, (0.2, 60.0))
    null_share: float = _num(0.3, (0.0, 0.9))  # scheduler target for the null label

    def __post_init__(self) -> None:
        for f in fields(self):
            lo_ok, hi_ok = f.metadata["domain"]
            value = getattr(self, f.name)
            if f.metadata["range"]:
                pair = _as_pair(f.name, value)
                for v in pair:
                    if not lo_ok <= v <= hi_ok:
                        raise ConfigError(
                            f"ViaPointConfig.{f.name}: {v!r} is outside [{lo_ok}, {hi_ok}]"
                        )
                object.__setattr__(self, f.name, pair)
            else:
                v = _as_number(f.name, value)
                if not lo_ok <= v <= hi_ok:
                    raise ConfigError(
                        f"ViaPointConfig.{f.name}: {v!r} is outside [{lo_ok}, {hi_ok}]"
                    )
                object.__setattr__(self, f.name, v)
        if self.tempo[0] <= 0.0:
            raise ConfigError("ViaPointConfig.tempo: must be positive")

    def as_record(self) -> dict[str, object]:
        """JSON-ready ``{field: value}`` (ranges as two-element lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def _as_number(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"ViaPointConfig.{name}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f"ViaPointConfig.{name}: must be finite, got {value!r}")
    return v


def _as_pair(name: str, value: object) -> tuple[float, float]:
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ConfigError(f"ViaPointConfig.{name}: expected a (low, high) pair, got {value!r}")
    lo, hi = (_as_number(name, v) for v in value)
    if lo > hi:
        raise ConfigError(f"ViaPointConfig.{name}: low {lo!r} is above high {hi!r}")
    return lo, hi


# --------------------------------------------------------------------------------------
# Operator style


@dataclass(frozen=True)
class ViaPointStyle:
    """One simulated person (drawn by :func:`draw_style`).

    Attributes:
        dominant: the dominant hand.
        tempo: speed factor (durations ÷ tempo).
        fitts_a_s, fitts_b_s_per_bit: Fitts' law MT = a + b·log2(2D/W + 1) at tempo 1.
        reaction_time_s: delay before a corrective submovement.
        sdn_base_m, sdn_speed_s: end-point error σ = σ_0 + k·D/T.
        coupling_lag_s: σ_c of bimanual onset / duration asynchrony.
        tremor_rms_m, tremor_hz: tremor RMS displacement and centre frequency.
        essential_tremor: whether the tremor is in the 4–8 Hz band.
        drift_rms_m: postural drift RMS.
        rotation_tremor_rad, rotation_drift_rad: orientation noise RMS angles.
        body_scale: workspace size factor.
        rest_height_m, rest_forward_m, rest_separation_m: rest pose of the hands.
        rest_roll_rad: palm roll at rest (mirrored between hands).
    """

    dominant: Side = Side.RIGHT
    tempo: float = 1.0
    fitts_a_s: float = 0.1
    fitts_b_s_per_bit: float = 0.1
    reaction_time_s: float = 0.2
    sdn_base_m: float = 0.001
    sdn_speed_s: float = 0.0023
    coupling_lag_s: float = 0.02
    tremor_rms_m: float = 0.0005
    tremor_hz: float = 10.0
    essential_tremor: bool = False
    drift_rms_m: float = 0.001
    rotation_tremor_rad: float = 0.002
    rotation_drift_rad: float = 0.004
    body_scale: float = 1.0
    rest_height_m: float = 1.0
    rest_forward_m: float = 0.33
    rest_separation_m: float = 0.35
    rest_roll_rad: float = 0.3

    @property
    def still(self) -> bool:
        """True when the hands carry no noise at all (a resting hand is exactly still)."""
        return self.tremor_rms_m == 0.0 and self.drift_rms_m == 0.0

    def as_record(self) -> dict[str, object]:
        """JSON-ready parameters (``dominant`` as ``"left"`` / ``"right"``)."""
        record = asdict(self)
        record["dominant"] = self.dominant.label
        return record


def _uniform(rng: np.random.Generator, pair: tuple[float, float]) -> float:
    return float(rng.uniform(pair[0], pair[1])) if pair[1] > pair[0] else float(pair[0])


def _log_uniform(rng: np.random.Generator, pair: tuple[float, float]) -> float:
    lo, hi = math.log(pair[0]), math.log(pair[1])
    return math.exp(float(rng.uniform(lo, hi))) if hi > lo else pair[0]


def draw_style(config: ViaPointConfig, rng: np.random.Generator) -> ViaPointStyle:
    """Draw one operator from the population ranges of ``config``."""
    c = config
    dominant = Side.LEFT if rng.random() < c.left_handed_share else Side.RIGHT
    still = bool(rng.random() < c.still_operator_share)
    essential = (not still) and bool(rng.random() < c.essential_tremor_share)
    tremor = 0.0 if still else _uniform(rng, c.tremor_rms_m)
    drift = 0.0 if still else _uniform(rng, c.drift_rms_m)
    lever = _uniform(rng, c.tremor_lever_m)
    return ViaPointStyle(
        dominant=dominant,
        tempo=_log_uniform(rng, c.tempo),
        fitts_a_s=_uniform(rng, c.fitts_a_s),
        fitts_b_s_per_bit=_uniform(rng, c.fitts_b_s_per_bit),
        reaction_time_s=_uniform(rng, c.reaction_time_s),
        sdn_base_m=_uniform(rng, c.sdn_base_m),
        sdn_speed_s=_uniform(rng, c.sdn_speed_s),
        coupling_lag_s=_uniform(rng, c.coupling_lag_s),
        tremor_rms_m=tremor,
        tremor_hz=_uniform(rng, c.essential_band_hz if essential else c.tremor_band_hz),
        essential_tremor=essential,
        drift_rms_m=drift,
        rotation_tremor_rad=tremor / lever,
        rotation_drift_rad=drift / lever,
        body_scale=_uniform(rng, c.body_scale),
        rest_height_m=_uniform(rng, c.rest_height_m),
        rest_forward_m=_uniform(rng, c.rest_forward_m),
        rest_separation_m=_uniform(rng, c.rest_separation_m),
        rest_roll_rad=_uniform(rng, c.rest_roll_rad),
    )


# --------------------------------------------------------------------------------------
# Minimum-jerk via-point paths


def min_jerk_profile(s: np.ndarray | float) -> np.ndarray:
    """Rest-to-rest minimum-jerk progress 10s³ − 15s⁴ + 6s⁵, s clipped to [0, 1]."""
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def _derivative_row(order: int, s: float) -> np.ndarray:
    """Coefficients of a_0..a_5 in dᵐ/dsᵐ Σ a_j s^j at s."""
    row = np.zeros(6)
    for j in range(order, 6):
        row[j] = math.factorial(j) / math.factorial(j - order) * s ** (j - order)
    return row


_D_AT_0 = [_derivative_row(m, 0.0) for m in range(5)]
_D_AT_1 = [_derivative_row(m, 1.0) for m in range(5)]


class MinJerkPath:
    """Minimum-jerk trajectory through via points (Flash & Hogan 1985), any dimension.

    ``points[k]`` is passed at ``times[k]``; the path starts and ends at rest (zero velocity
    and acceleration) and is a quintic per segment. On segment k with h_k = t_{k+1} − t_k
    and s = (t − t_k)/h_k, x = Σ_j a_kj s^j; the 6K coefficients solve 2K position
    conditions, 4 end conditions and 4 conditions per interior via point: derivatives 1–4
    continuous (a free via velocity, the optimum is C⁴), or, where ``via_velocity[k]`` is
    given, ẋ = v and ẍ = 0 on both sides (the segments are then independent quintics
    joined with a non-zero via velocity). Evaluation clamps t to [times[0], times[-1]].
    """

    def __init__(
        self,
        times: Sequence[float] | np.ndarray,
        points: np.ndarray,
        via_velocity: dict[int, np.ndarray] | None = None,
    ) -> None:
        t = np.asarray(times, dtype=float).reshape(-1)
        x = np.asarray(points, dtype=float)
        if x.ndim == 1:
            x = x[:, None]
        if t.size < 2 or x.shape[0] != t.size:
            raise ConfigError(f"MinJerkPath: need ≥ 2 times matching the points, got {t.size}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x))):
            raise ConfigError("MinJerkPath: times and points must be finite")
        h = np.diff(t)
        if np.any(h <= 0.0):
            raise ConfigError("MinJerkPath: times must be strictly increasing")
        k = t.size - 1
        given = via_velocity or {}
        if any(not 0 < i < k for i in given):
            raise ConfigError("MinJerkPath: via_velocity keys must be interior knot indices")
        a = np.zeros((6 * k, 6 * k))
        b = np.zeros((6 * k, x.shape[1]))
        row = 0
        for i in range(k):
            a[row, 6 * i : 6 * i + 6], b[row] = _D_AT_0[0], x[i]
            a[row + 1, 6 * i : 6 * i + 6], b[row + 1] = _D_AT_1[0], x[i + 1]
            row += 2
        for m in (1, 2):  # start and end at rest
            a[row, 0:6] = _D_AT_0[m] / h[0] ** m
            a[row + 1, 6 * (k - 1) :] = _D_AT_1[m] / h[-1] ** m
            row += 2
        for i in range(1, k):
            left, right = slice(6 * (i - 1), 6 * i), slice(6 * i, 6 * i + 6)
            if i in given:  # imposed via velocity, zero acceleration, on both sides
                for m, value in ((1, given[i]), (2, 0.0)):
                    a[row, left], b[row] = _D_AT_1[m] / h[i - 1] ** m, value
                    a[row + 1, right], b[row + 1] = _D_AT_0[m] / h[i] ** m, value
                    row += 2
                continue
            for m in range(1, 5):  # continuity
                a[row, left] = _D_AT_1[m] / h[i - 1] ** m
                a[row, right] = -_D_AT_0[m] / h[i] ** m
                row += 1
        self.times = t
        self.points = x
        self._h = h
        self._coef = np.linalg.solve(a, b).reshape(k, 6, x.shape[1])

    @property
    def start(self) -> float:
        return float(self.times[0])

    @property
    def end(self) -> float:
        return float(self.times[-1])

    def _locate(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        tt = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), self.times[0], self.times[-1])
        seg = np.clip(np.searchsorted(self.times, tt, side="right") - 1, 0, self._h.size - 1)
        return seg, (tt - self.times[seg]) / self._h[seg]

    def position(self, t: np.ndarray | float) -> np.ndarray:
        """x(t), shape (n, dim)."""
        seg, s = self._locate(t)
        c = self._coef[seg]
        out = c[:, 5]
        for j in range(4, -1, -1):
            out = out * s[:, None] + c[:, j]
        return out

    def velocity(self, t: np.ndarray | float) -> np.ndarray:
        """ẋ(t), shape (n, dim) (zero outside [start, end])."""
        seg, s = self._locate(t)
        c = self._coef[seg]
        out = 5.0 * c[:, 5]
        for j in range(4, 0, -1):
            out = out * s[:, None] + j * c[:, j]
        return out / self._h[seg][:, None]


def _chord_knots(points: np.ndarray, duration: float, floor: float = 0.3) -> np.ndarray:
    """Knot times 0..duration spaced by chord length (each segment ≥ floor × mean)."""
    k = points.shape[0] - 1
    chord = np.linalg.norm(np.diff(points, axis=0), axis=1)
    share = chord / chord.sum() if chord.sum() > 0 else np.full(k, 1.0 / k)
    share = np.maximum(share, floor / k)
    return np.concatenate([[0.0], np.cumsum(share / share.sum())]) * duration


# --------------------------------------------------------------------------------------
# Pieces of a hand's (or an object's) timeline


@dataclass(frozen=True, eq=False)
class _Hold:
    """Constant pose on [t0, t1]: exactly still."""

    t0: float
    t1: float
    p: np.ndarray
    rot: Rotation

    def pose(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = t.shape[0]
        return np.tile(self.p, (n, 1)), np.tile(self.rot.as_quat(), (n, 1))

    def end_pose(self) -> tuple[np.ndarray, Rotation]:
        return self.p, self.rot


@dataclass(frozen=True, eq=False)
class _Move:
    """Via-point minimum-jerk movement on [t0, t1] with a superposed correction.

    p(t) = path(t) + d·s((t − t_c)/T_c),  R(t) = base·exp(turn(t)),
    s the minimum-jerk profile, d the correction displacement (−end error).
    """

    t0: float
    t1: float
    path: MinJerkPath
    base: Rotation
    turn: MinJerkPath | None = None
    correction: tuple[float, float, np.ndarray] | None = None  # onset (s), duration (s), d (m)

    def pose(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.path.position(t)
        if self.correction is not None:
            onset, duration, d = self.correction
            p = p + min_jerk_profile((t - onset) / duration)[:, None] * d
        if self.turn is None:
            return p, np.tile(self.base.as_quat(), (t.shape[0], 1))
        return p, (self.base * Rotation.from_rotvec(self.turn.position(t))).as_quat()

    def end_pose(self) -> tuple[np.ndarray, Rotation]:
        p = self.path.points[-1].copy()
        if self.correction is not None:
            p = p + self.correction[2]
        rot = (
            self.base
            if self.turn is None
            else self.base * Rotation.from_rotvec(self.turn.points[-1])
        )
        return p, rot


@dataclass(frozen=True, eq=False)
class _Carried:
    """A hand rigidly attached to a moving object: p = c + R_o·o_p, R = R_o·o_R."""

    t0: float
    t1: float
    carrier: _Move
    offset_p: np.ndarray
    offset_rot: Rotation

    def pose(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c, q = self.carrier.pose(t)
        r = Rotation.from_quat(q)
        return c + r.apply(self.offset_p), (r * self.offset_rot).as_quat()

    def end_pose(self) -> tuple[np.ndarray, Rotation]:
        c, r = self.carrier.end_pose()
        return c + r.apply(self.offset_p), r * self.offset_rot


_Piece = _Hold | _Move | _Carried


class _Track:
    """One hand's timeline: contiguous pieces from t = 0, and the pose where it ends."""

    def __init__(self, p: np.ndarray, rot: Rotation) -> None:
        self.pieces: list[_Piece] = []
        self.end = 0.0
        self.p = np.array(p, dtype=float)
        self.rot = rot

    def hold_to(self, t: float) -> None:
        """Stay exactly still until ``t`` (merging with a preceding hold)."""
        if t <= self.end:
            return
        last = self.pieces[-1] if self.pieces else None
        if isinstance(last, _Hold):
            self.pieces[-1] = _Hold(last.t0, t, last.p, last.rot)
        else:
            self.pieces.append(_Hold(self.end, t, self.p.copy(), self.rot))
        self.end = t

    def append(self, piece: _Piece) -> None:
        self.hold_to(piece.t0)
        self.pieces.append(piece)
        self.end = piece.t1
        self.p, self.rot = piece.end_pose()

    def pose(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (n, 3) and quaternions (n, 4) at times ``t`` (any order)."""
        starts = np.array([piece.t0 for piece in self.pieces])
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.pieces) - 1)
        p = np.empty((t.shape[0], 3))
        q = np.empty((t.shape[0], 4))
        order = np.argsort(idx, kind="stable")
        for group in np.split(order, np.flatnonzero(np.diff(idx[order])) + 1):
            piece = self.pieces[idx[group[0]]]
            p[group], q[group] = piece.pose(np.clip(t[group], piece.t0, piece.t1))
        return p, q


# --------------------------------------------------------------------------------------
# Noise as a function of time


@dataclass(frozen=True, eq=False)
class _SineBank:
    """x(t) = Σ_k a_k ⊙ sin(2π f_k t + φ_k), a_k, φ_k ∈ R³; RMS of ‖x‖ fixed at build."""

    freq: np.ndarray  # (K,) Hz
    amp: np.ndarray  # (K, 3)
    phase: np.ndarray  # (K, 3) rad

    @staticmethod
    def build(rng: np.random.Generator, rms: float, freq: np.ndarray) -> _SineBank | None:
        """Components at ``freq`` with random amplitudes scaled so E‖x‖² = rms²."""
        if rms <= 0.0:
            return None
        amp = rng.normal(size=(freq.size, 3))
        amp *= rms / math.sqrt(0.5 * float(np.sum(amp**2)))
        return _SineBank(freq, amp, rng.uniform(0.0, 2.0 * math.pi, size=(freq.size, 3)))

    def __call__(self, t: np.ndarray) -> np.ndarray:
        arg = 2.0 * math.pi * t[:, None, None] * self.freq[None, :, None] + self.phase
        return np.einsum("nkd,kd->nd", np.sin(arg), self.amp)


@dataclass(frozen=True, eq=False)
class _HandNoise:
    """Tremor + drift of one hand: position offsets (m) and local rotation vectors (rad)."""

    position: tuple[_SineBank, ...]
    rotation: tuple[_SineBank, ...]

    @staticmethod
    def build(rng: np.random.Generator, style: ViaPointStyle, config: ViaPointConfig) -> _HandNoise:
        band = config.essential_band_hz if style.essential_tremor else config.tremor_band_hz
        half = 0.4 if style.essential_tremor else 0.75  # Hz, half-width around the centre

        def tremor_freq() -> np.ndarray:
            f = style.tremor_hz + rng.uniform(-half, half, size=6)
            return np.clip(f, band[0], band[1])

        def drift_freq() -> np.ndarray:
            lo, hi = np.log(config.drift_band_hz)
            return np.exp(rng.uniform(lo, hi, size=3))

        pos = (
            _SineBank.build(rng, style.tremor_rms_m, tremor_freq()),
            _SineBank.build(rng, style.drift_rms_m, drift_freq()),
        )
        rot = (
            _SineBank.build(rng, style.rotation_tremor_rad, tremor_freq()),
            _SineBank.build(rng, style.rotation_drift_rad, drift_freq()),
        )
        return _HandNoise(
            tuple(b for b in pos if b is not None), tuple(b for b in rot if b is not None)
        )

    def apply(self, t: np.ndarray, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        for bank in self.position:
            p = p + bank(t)
        if self.rotation:
            rv = sum(bank(t) for bank in self.rotation)
            q = (Rotation.from_quat(q) * Rotation.from_rotvec(rv)).as_quat()
        return p, q


# --------------------------------------------------------------------------------------
# The activity script (planner)


class _Script:
    """Plans both hands' timelines and the label timeline, activity by activity."""

    def __init__(
        self, style: ViaPointStyle, config: ViaPointConfig, rng: np.random.Generator
    ) -> None:
        self.style = style
        self.config = config
        self.rng = rng
        s = style
        self.lo = np.array([0.18 * s.body_scale, -0.5 * s.body_scale, s.rest_height_m - 0.12])
        self.hi = np.array([0.72 * s.body_scale, 0.5 * s.body_scale, s.rest_height_m + 0.40])
        self.rest: dict[Side, tuple[np.ndarray, Rotation]] = {}
        for side in SIDES:
            p = np.array(
                [s.rest_forward_m, _Y_SIGN[side] * s.rest_separation_m / 2, s.rest_height_m]
            )
            self.rest[side] = (p, self.hand_rot(side, s.rest_roll_rad, 0.0, 0.0))
        self.tracks = {side: _Track(*self.rest[side]) for side in SIDES}
        self.label_ends: list[float] = []
        self.label_names: list[str] = []
        self.seconds = dict.fromkeys(ACTION_LABELS, 0.0)
        slot = (1.0 - config.null_share) / 6.0
        dom, other = style.dominant, style.dominant.other
        self.targets = {
            NULL_LABEL: config.null_share,
            FIXED_OFFSET: slot,
            SELF_HANDOVER: slot,
            HAND_SEEKING[dom]: 2 * slot * config.dominant_share,
            HAND_SEEKING[other]: 2 * slot * (1 - config.dominant_share),
            HAND_FIXED[other]: 2 * slot * config.dominant_share,  # dominant hand works
            HAND_FIXED[dom]: 2 * slot * (1 - config.dominant_share),
        }

    # ---- small helpers ---------------------------------------------------------------

    def u(self, pair: tuple[float, float]) -> float:
        return _uniform(self.rng, pair)

    def hand_rot(self, side: Side, roll: float, pitch: float, yaw: float) -> Rotation:
        """Hand orientation, mirrored between sides (roll and yaw flip sign with y)."""
        sign = _Y_SIGN[side]
        return Rotation.from_euler("ZYX", [sign * yaw, pitch, sign * roll])

    def clip(self, p: np.ndarray, margin: np.ndarray | float = 0.0) -> np.ndarray:
        return np.clip(p, self.lo + margin, self.hi - margin)

    def fitts(self, distance: float, width: float) -> float:
        """MT = (a + b·log2(2D/W + 1)) / tempo (s)."""
        s = self.style
        bits = math.log2(2.0 * distance / width + 1.0)
        return (s.fitts_a_s + s.fitts_b_s_per_bit * bits) / s.tempo

    def duration(self, distance: float, width: float, peak: tuple[float, float]) -> float:
        """Fitts time clipped so the peak speed 1.875·D/T lies in ``peak`` (m/s)."""
        t = self.fitts(distance, width)
        if distance <= 0.0:
            return max(t, 0.1)
        return float(
            np.clip(t, MIN_JERK_PEAK * distance / peak[1], MIN_JERK_PEAK * distance / peak[0])
        )

    def dwell(self, pair: tuple[float, float]) -> float:
        return self.u(pair) / self.style.tempo

    def random_rotvec(self, lo: float, hi: float) -> np.ndarray:
        v = self.rng.normal(size=3)
        return v / np.linalg.norm(v) * self.rng.uniform(lo, hi)

    def sample_point(
        self,
        anchor: np.ndarray,
        distance: float,
        side: Side | None = None,
        avoid: np.ndarray | None = None,
        tries: int = 24,
    ) -> np.ndarray:
        """A workspace point about ``distance`` from ``anchor`` (on ``side``'s half,
        ≥ 0.12 m from ``avoid``): best of uniform candidates, rescaled onto the sphere."""
        cand = self.rng.uniform(self.lo, self.hi, size=(tries, 3))
        if side is not None:
            cand[:, 1] = _Y_SIGN[side] * np.maximum(_Y_SIGN[side] * cand[:, 1], -0.03)
        d = np.linalg.norm(cand - anchor, axis=1)
        cost = np.abs(d - distance)
        if avoid is not None:
            cost += 10.0 * (np.linalg.norm(cand - avoid, axis=1) < 0.12)
        best = cand[int(np.argmin(cost))]
        offset = best - anchor
        norm = float(np.linalg.norm(offset))
        point = anchor + offset * (distance / norm) if norm > 1e-9 else best
        return self.clip(point)

    # ---- timeline bookkeeping --------------------------------------------------------

    @property
    def label_end(self) -> float:
        return self.label_ends[-1] if self.label_ends else 0.0

    def sync(self) -> float:
        """Hold every hand until the later track end; return that time."""
        t = max(track.end for track in self.tracks.values())
        for track in self.tracks.values():
            track.hold_to(t)
        return t

    def mark(self, label: str, t: float) -> None:
        """Label [label_end, t) with ``label``."""
        start = self.label_end
        if t <= start:
            return
        if self.label_names and self.label_names[-1] == label:
            self.label_ends[-1] = t
        else:
            self.label_ends.append(t)
            self.label_names.append(label)
        self.seconds[label] += t - start

    def begin(self) -> float:
        """Start a labelled phase: both hands still, the gap before it labelled null."""
        t = self.sync()
        self.mark(NULL_LABEL, t)
        return t

    # ---- movements -------------------------------------------------------------------

    def end_error(self, delta: np.ndarray, duration: float, cap: float = math.inf) -> np.ndarray:
        """Signal-dependent end-point error of a segment (σ = σ_0 + k·D/T, anisotropic)."""
        distance = float(np.linalg.norm(delta))
        if distance < 1e-9 or duration <= 0.0:
            return np.zeros(3)
        along = delta / distance
        sigma = self.style.sdn_base_m + self.style.sdn_speed_s * distance / duration
        n = self.rng.normal(size=3)
        across = n - (n @ along) * along
        e = sigma * (self.rng.normal() * along + self.config.sdn_across_ratio * across)
        norm = float(np.linalg.norm(e))
        limit = min(0.25 * distance, cap)
        return e * (limit / norm) if norm > limit else e

    def make_move(
        self,
        start: np.ndarray,
        base: Rotation,
        t0: float,
        knots: np.ndarray,
        points: np.ndarray,
        turns: np.ndarray | None,
        width: float,
        turn_knots: np.ndarray | None = None,
        cap: float = math.inf,
        via_velocity: dict[int, np.ndarray] | None = None,
    ) -> _Move:
        """A via-point move from ``start`` through ``points[1:]`` at ``t0 + knots``.

        Via and end points get signal-dependent errors; the end error is taken out by a
        corrective submovement one reaction time after the last segment's midpoint.
        ``turns`` are rotation vectors relative to ``base`` at ``turn_knots`` (default:
        the position knots). Errors are at most ``cap`` (m) and a quarter of their
        segment's length.
        """
        pts = np.array(points, dtype=float)
        pts[0] = start
        errors = [
            self.end_error(pts[k] - pts[k - 1], knots[k] - knots[k - 1], cap)
            for k in range(1, len(pts))
        ]
        noisy = pts.copy()
        noisy[1:] += np.array(errors)
        path = MinJerkPath(t0 + knots, noisy, via_velocity)
        t1 = path.end
        correction = None
        e = errors[-1]
        if float(np.linalg.norm(e)) > 1e-6:
            # the error shows from the last segment's peak-velocity point on
            onset = t0 + 0.5 * (knots[-2] + knots[-1]) + self.style.reaction_time_s
            dur = max(0.08, self.fitts(float(np.linalg.norm(e)), width))
            correction = (onset, dur, -e)
            t1 = max(t1, onset + dur)
        turn = None
        if turns is not None and float(np.abs(turns).max()) > 1e-9:
            tk = knots if turn_knots is None else turn_knots
            turn = MinJerkPath(t0 + tk, turns)
            t1 = max(t1, turn.end)
        return _Move(t0, t1, path, base, turn, correction)

    def move(
        self,
        side: Side,
        t0: float,
        knots: np.ndarray,
        points: np.ndarray,
        turns: np.ndarray | None = None,
        width: float = 0.03,
        turn_knots: np.ndarray | None = None,
        cap: float = math.inf,
        via_velocity: dict[int, np.ndarray] | None = None,
    ) -> float:
        """Append a via-point move of hand ``side`` (starting no earlier than its track
        end); return its end time."""
        track = self.tracks[side]
        t0 = max(t0, track.end)
        piece = self.make_move(
            track.p, track.rot, t0, knots, points, turns, width, turn_knots, cap, via_velocity
        )
        track.append(piece)
        return piece.t1

    def reach(
        self,
        side: Side,
        target: np.ndarray,
        rot: Rotation | None = None,
        t0: float | None = None,
        duration: float | None = None,
        peak: tuple[float, float] | None = None,
        via: Sequence[np.ndarray] = (),
        width: float | None = None,
    ) -> float:
        """Point-to-point (optionally via-point) reach with a min-jerk-timed rotation."""
        track = self.tracks[side]
        t0 = track.end if t0 is None else max(t0, track.end)
        points = np.array([track.p, *via, target], dtype=float)
        length = float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))
        delta = np.zeros(3) if rot is None else (track.rot.inv() * rot).as_rotvec()
        if length < 1e-4 and float(np.linalg.norm(delta)) < 1e-4:
            return track.end
        w = self.u(self.config.target_width_m) if width is None else width
        if duration is None:
            duration = self.duration(length, w, peak or self.config.reach_peak_speed_m_s)
        duration = max(duration, 0.12)
        knots = _chord_knots(points, duration)
        turns = np.array([np.zeros(3), delta])
        return self.move(side, t0, knots, points, turns, w, np.array([0.0, duration]))

    def reach_both(
        self,
        targets: dict[Side, tuple[np.ndarray, Rotation | None]],
        peak: tuple[float, float] | None = None,
        t0: float | None = None,
    ) -> float:
        """Coupled bimanual reach: one shared duration (the longer Fitts time) and onset /
        end asynchronies of a few tens of ms (Kelso et al. 1979)."""
        t0 = self.sync() if t0 is None else t0
        width = self.u(self.config.target_width_m)
        peak = peak or self.config.reach_peak_speed_m_s
        common = max(
            self.duration(float(np.linalg.norm(p - self.tracks[side].p)), width, peak)
            for side, (p, _) in targets.items()
        )
        lag = self.style.coupling_lag_s
        end = t0
        for side, (p, rot) in targets.items():
            onset = abs(float(self.rng.normal(0.0, lag)))
            dur = max(0.5 * common, common + float(self.rng.normal(0.0, lag)))
            end = max(end, self.reach(side, p, rot, t0 + onset, dur, width=width))
        return end

    # ---- scheduler -------------------------------------------------------------------

    def choose(self, labels: Sequence[str], floor: float = 1e-3) -> str:
        """Draw among ``labels`` with probability ∝ (positive quota deficit in s)² + floor."""
        horizon = sum(self.seconds.values()) + 5.0
        weights = np.array(
            [max(self.targets[lb] * horizon - self.seconds[lb], 0.0) ** 2 + floor for lb in labels]
        )
        return labels[int(self.rng.choice(len(labels), p=weights / weights.sum()))]

    def activity(self) -> None:
        """Plan the next activity chosen by the quota scheduler."""
        label = self.choose(ACTION_LABELS)
        if label == NULL_LABEL:
            (self.idle if self.rng.random() < 0.5 else self.independent)()
        elif label == FIXED_OFFSET:
            self.carry()
        elif label == SELF_HANDOVER:
            self.handover(None)
        elif label in HAND_FIXED.values():
            self.hand_fixed(next(s for s in SIDES if HAND_FIXED[s] == label), None)
        else:
            seeker = next(s for s in SIDES if HAND_SEEKING[s] == label)
            # what the fetched object is for: mostly a next task (sharing its null
            # positioning phase), sometimes just bringing it back
            follow = self.choose([*HAND_FIXED.values(), SELF_HANDOVER, NULL_LABEL], floor=1.0)
            if follow == NULL_LABEL:
                self.retrieve(seeker)
            elif follow == SELF_HANDOVER:
                self.handover(seeker)
            else:
                self.hand_fixed(next(s for s in SIDES if HAND_FIXED[s] == follow), seeker)
        if self.rng.random() < 0.25:  # a short rest between activities
            t = self.sync() + self.dwell((0.2, 0.8))
            for track in self.tracks.values():
                track.hold_to(t)
        self.mark(NULL_LABEL, self.sync())

    # ---- activities ------------------------------------------------------------------

    def idle(self) -> None:
        """Rest, with a small slow fidget of either hand now and then (null)."""
        t0 = self.begin()
        end = t0 + self.dwell(self.config.idle_s)
        for side in SIDES:
            if self.rng.random() < 0.5:
                track = self.tracks[side]
                target = self.clip(track.p + self.rng.uniform(-0.03, 0.03, size=3))
                start = t0 + self.rng.uniform(0.0, max(end - t0 - 0.6, 0.0))
                self.reach(
                    side,
                    target,
                    track.rot * Rotation.from_rotvec(self.random_rotvec(0.0, 0.2)),
                    t0=start,
                    peak=(0.05, 0.3),
                )
            self.tracks[side].hold_to(end)

    def independent(self) -> None:
        """Both hands move on their own, with unrelated timing and targets (null)."""
        t0 = self.begin()
        end = t0 + self.dwell(self.config.independent_s)
        for side in SIDES:
            track = self.tracks[side]
            t = t0 + self.rng.uniform(0.0, 0.6)
            while t < end:
                other = self.tracks[side.other].p
                target = self.sample_point(track.p, self.rng.uniform(0.05, 0.35), side, other)
                rot = track.rot * Rotation.from_rotvec(self.random_rotvec(0.0, 0.5))
                t = self.reach(side, target, rot, t0=t) + self.dwell((0.1, 0.9))

    def seek(self, seeker: Side) -> None:
        """``<seeker>_hand_seeking``: a fast, slightly curved reach; the other hand still.
        The grasp dwell after it is null."""
        t0 = self.begin()
        track = self.tracks[seeker]
        start = track.p.copy()
        target = self.sample_point(
            start, self.u(self.config.seek_distance_m), seeker, self.tracks[seeker.other].p
        )
        chord = target - start
        length = float(np.linalg.norm(chord))
        horizontal = np.cross(_Z, chord)
        hn = float(np.linalg.norm(horizontal))
        lateral = horizontal / hn if hn > 1e-9 else np.zeros(3)
        via = 0.5 * (start + target) + length * (
            self.rng.uniform(0.02, 0.12) * _Z + self.rng.uniform(-0.06, 0.06) * lateral
        )
        width = self.u(self.config.target_width_m)
        duration = self.duration(length, width, self.config.seek_peak_speed_m_s)
        rot = track.rot * Rotation.from_rotvec(self.random_rotvec(0.2, 0.8))
        self.reach(seeker, target, rot, t0, duration, via=[via], width=width)
        self.mark(HAND_SEEKING[seeker], self.sync())
        track.hold_to(track.end + self.dwell(self.config.grasp_dwell_s))

    def retrieve(self, seeker: Side) -> None:
        """Seek, grasp, bring the object back near the body (the return is null); the
        other hand sometimes moves over to take it."""
        self.seek(seeker)
        rest_p, rest_rot = self.rest[seeker]
        back = self.clip(rest_p + self.rng.uniform(-0.06, 0.06, size=3))
        self.reach(seeker, back, rest_rot)
        if self.rng.random() < 0.4:
            other = seeker.other
            p = self.clip(0.5 * (back + self.tracks[other].p) + self.rng.uniform(-0.04, 0.04, 3))
            self.reach(other, p, t0=self.tracks[seeker].end - self.rng.uniform(0.0, 0.3))

    def carry(self) -> None:
        """``fixed_offset``: grasp a box with both hands and carry / lift / turn it."""
        c = self.config
        self.begin()
        width = self.u(c.separation_m)
        margin = np.array([0.5 * width, 0.5 * width, 0.0]) * 0.7
        centre = self.clip(
            np.array(
                [
                    self.style.rest_forward_m + self.rng.uniform(0.0, 0.15),
                    self.rng.uniform(-0.1, 0.1),
                    self.style.rest_height_m + self.rng.uniform(-0.08, 0.02),
                ]
            ),
            margin,
        )
        obj_rot = Rotation.from_rotvec([0.0, 0.0, self.rng.uniform(-0.35, 0.35)])
        grips: dict[Side, tuple[np.ndarray, Rotation]] = {}
        roll, pitch = self.rng.uniform(0.8, 1.5), self.rng.uniform(-0.3, 0.3)
        for side in SIDES:
            p = centre + obj_rot.apply([0.0, _Y_SIGN[side] * width / 2, 0.0])
            grips[side] = (
                p,
                obj_rot * self.hand_rot(side, roll, pitch, self.rng.uniform(-0.2, 0.2)),
            )
        self.reach_both(grips)
        t = self.sync() + self.dwell(c.grasp_dwell_s)  # grasp
        for track in self.tracks.values():
            track.hold_to(t)
        self.begin()
        # the object frame: centre between the hands, rotation obj_rot (hands are at grips)
        centre = 0.5 * (self.tracks[Side.LEFT].p + self.tracks[Side.RIGHT].p)
        offsets = {
            side: (
                obj_rot.inv().apply(self.tracks[side].p - centre),
                obj_rot.inv() * self.tracks[side].rot,
            )
            for side in SIDES
        }
        for _ in range(int(self.rng.integers(1, 4))):  # 1–3 legs, each from rest to rest
            kind = self.rng.choice(["move", "lift", "turn"])
            angle = self.rng.uniform(0.0, 2.0 * math.pi)
            dist = self.u(c.carry_distance_m) * (0.4 if kind == "turn" else 1.0)
            rise = self.rng.uniform(0.05, 0.2) if kind == "lift" else self.rng.uniform(-0.03, 0.08)
            goal = self.clip(
                centre + np.array([dist * math.cos(angle), dist * math.sin(angle), rise]), margin
            )
            lift = self.u(c.carry_lift_m)
            vias = [centre + 0.3 * (goal - centre) + lift * _Z]
            if self.rng.random() < 0.5:
                vias.append(centre + 0.75 * (goal - centre) + 0.6 * lift * _Z)
            points = np.array([centre, *vias, goal])
            length = float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))
            duration = self.duration(length, 0.05, c.carry_peak_speed_m_s)
            knots = _chord_knots(points, duration)
            turn_total = self.u(c.carry_turn_rad) * (1.0 if kind == "turn" else 0.4)
            turn_total *= self.rng.choice([-1.0, 1.0])
            axis = obj_rot.inv().apply(_Z)
            turns = np.outer(knots / duration, axis * turn_total)
            t0 = self.sync()
            carrier = self.make_move(centre, obj_rot, t0, knots, points, turns, 0.05)
            for side in SIDES:
                self.tracks[side].append(_Carried(t0, carrier.t1, carrier, *offsets[side]))
            centre, obj_rot = carrier.end_pose()
        self.mark(FIXED_OFFSET, self.sync())
        t = self.sync() + self.dwell(c.grasp_dwell_s)  # release
        for track in self.tracks.values():
            track.hold_to(t)
        if self.rng.random() < 0.4:  # withdraw both hands a little
            targets = {}
            for side in SIDES:
                p = self.tracks[side].p
                step = np.array(
                    [
                        -self.rng.uniform(0.03, 0.12),
                        _Y_SIGN[side] * self.rng.uniform(0.0, 0.08),
                        0.0,
                    ]
                )
                targets[side] = (self.clip(p + step), self.rest[side][1])
            self.reach_both(targets)

    def hand_fixed(self, holder: Side, fetcher: Side | None) -> None:
        """``<holder>_hand_fixed``: the holder holds an object still while the other hand
        twists, pulls, stirs, wipes, pours or works carefully near it."""
        c = self.config
        worker = holder.other
        variant = str(self.rng.choice(_WORK_VARIANTS))
        sep = (
            (c.separation_m[0], min(0.3, c.separation_m[1]))
            if variant in ("twist", "pull")
            else c.separation_m
        )
        hold_p = self.clip(
            np.array(
                [
                    self.style.rest_forward_m + self.rng.uniform(0.0, 0.15),
                    _Y_SIGN[holder] * self.rng.uniform(0.0, 0.15),
                    self.style.rest_height_m + self.rng.uniform(-0.05, 0.08),
                ]
            )
        )
        hold_rot = self.hand_rot(
            holder,
            self.rng.uniform(0.6, 1.4),
            self.rng.uniform(-0.3, 0.3),
            self.rng.uniform(-0.3, 0.3),
        )
        if variant in ("twist", "pull"):
            direction = np.array(
                [self.rng.uniform(-0.2, 0.2), _Y_SIGN[worker] * self.rng.uniform(0.0, 0.5), 1.0]
            )
            work_rot = self.hand_rot(
                worker, self.rng.uniform(-0.2, 0.3), self.rng.uniform(0.2, 0.8), 0.0
            )
        else:
            direction = np.array(
                [
                    self.rng.uniform(-0.4, 0.4),
                    _Y_SIGN[worker] * self.rng.uniform(0.4, 1.0),
                    self.rng.uniform(-0.1, 0.6),
                ]
            )
            work_rot = self.hand_rot(
                worker,
                self.rng.uniform(0.0, 0.8),
                self.rng.uniform(-0.2, 0.5),
                self.rng.uniform(-0.3, 0.3),
            )
        work_p = self.clip(hold_p + self.u(sep) * direction / np.linalg.norm(direction))
        if np.linalg.norm(work_p - hold_p) < sep[0]:  # clipped: go the other way round
            direction[0] = -direction[0]
            direction[2] = abs(direction[2]) + 0.5
            work_p = self.clip(hold_p + sep[0] * 1.2 * direction / np.linalg.norm(direction))
        # bringing the hands into position (null); a fetching hand first reaches for its
        # object (jar, bowl / tool), and sometimes the second hand then fetches its own
        places = {holder: (hold_p, hold_rot), worker: (work_p, work_rot)}
        fetchers = [] if fetcher is None else [fetcher]
        if fetcher is not None and self.rng.random() < 0.5:
            fetchers.append(fetcher.other)
        for side in fetchers:
            self.seek(side)
            self.reach(side, *places[side])
        first = [side for side in (holder, worker) if side not in fetchers]
        t_first = self.tracks[first[0]].end if first else 0.0
        for k, side in enumerate(first):  # the holder first, the worker overlapping
            start = self.tracks[side].end + (self.rng.uniform(0.0, 0.4) if k else 0.0)
            self.reach(side, *places[side], t0=min(start, t_first) if k else start)
            t_first = self.tracks[side].end
        self.begin()
        self.work(worker, variant, self.tracks[holder].p, self.dwell(c.work_duration_s))
        self.mark(HAND_FIXED[holder], self.sync())
        if self.rng.random() < 0.5:  # the worker withdraws (null)
            p = self.tracks[worker].p
            back = self.clip(
                p
                + np.array(
                    [
                        -self.rng.uniform(0.0, 0.1),
                        _Y_SIGN[worker] * self.rng.uniform(0.03, 0.15),
                        self.rng.uniform(-0.03, 0.05),
                    ]
                )
            )
            self.reach(worker, back, self.rest[worker][1])

    def work(self, side: Side, variant: str, anchor: np.ndarray, duration: float) -> None:
        """One manipulation episode of hand ``side`` near the still hand at ``anchor``.

        The pattern is a single via-point minimum-jerk path (positions and rotation
        vectors on shared knots) lasting about ``duration``; v is the working speed.
        """
        c = self.config
        track = self.tracks[side]
        base = track.p.copy()
        lo, hi = c.work_speed_m_s
        v = float(np.clip(_log_uniform(self.rng, c.work_speed_m_s) * self.style.tempo, lo, hi))
        away = base - anchor
        away /= max(float(np.linalg.norm(away)), 1e-9)
        flat = np.array([away[0], away[1], 0.0])
        flat = (
            flat / np.linalg.norm(flat)
            if np.linalg.norm(flat) > 1e-6
            else np.array([1.0, 0.0, 0.0])
        )
        local_z = track.rot.inv().apply(_Z)
        points: list[np.ndarray] = [base]
        angles: list[np.ndarray] = [np.zeros(3)]
        knots: list[float] = [0.0]
        if variant == "twist":  # turn the lid about the vertical axis, arc around it
            theta = self.rng.uniform(0.4, 1.2)
            omega = self.rng.uniform(1.5, 5.0) * self.style.tempo
            half = max(0.2, MIN_JERK_PEAK * theta / omega)
            radius = self.rng.uniform(0.01, 0.03)
            axis_p = base - radius * flat
            phis = [theta / 2, theta, theta / 2, 0.0] * max(1, round(duration / (2 * half)))
            rise = self.rng.uniform(0.0, 0.01)  # the lid comes up a little
            for k, phi in enumerate(phis, start=1):
                rz = Rotation.from_rotvec(phi * _Z)
                points.append(axis_p + rz.apply(base - axis_p) + rise * k / len(phis) * _Z)
                angles.append(phi * local_z)
                knots.append(knots[-1] + half / 2)
        elif variant == "pull":  # pull the lid / cork away from the holder and back
            amp = self.rng.uniform(0.03, 0.12)
            seg = max(0.15, MIN_JERK_PEAK * amp / v)
            for _ in range(max(1, round(duration / (2 * seg)))):
                for p in (base + amp * away, base):
                    points.append(p)
                    angles.append(self.random_rotvec(0.0, 0.15))
                    knots.append(knots[-1] + seg)
        elif variant == "stir":  # circles in a horizontal plane
            radius = self.rng.uniform(0.02, 0.07)
            v = min(v, 2.0 * math.pi * radius * 2.0)  # ≤ 2 turns/s
            centre = base - radius * flat
            phi0 = math.atan2(*(base - centre)[1::-1])
            sense = self.rng.choice([-1.0, 1.0])
            seg = (2.0 * math.pi * radius / 6.0) / v
            for k in range(1, 6 * max(1, round(duration / (6 * seg))) + 1):
                phi = phi0 + sense * k * math.pi / 3
                points.append(centre + radius * np.array([math.cos(phi), math.sin(phi), 0.0]))
                angles.append(0.1 * math.sin(phi) * local_z)
                knots.append(knots[-1] + seg)
        elif variant == "wipe":  # back-and-forth strokes across the held board
            amp = self.rng.uniform(0.05, 0.25)
            stroke_dir = Rotation.from_rotvec(self.rng.uniform(-0.5, 0.5) * _Z).apply(
                np.cross(_Z, flat)
            )
            seg = max(0.2, MIN_JERK_PEAK * amp / v)
            n = max(2, round(duration / seg))
            for k in range(n):
                sign = 1.0 if k % 2 == 0 else -1.0
                points.append(base + sign * 0.5 * amp * stroke_dir + 0.01 * k * flat)
                angles.append(0.05 * sign * local_z)
                knots.append(knots[-1] + (0.5 if k == 0 else 1.0) * seg)
            points.append(base)
            angles.append(np.zeros(3))
            knots.append(knots[-1] + 0.5 * seg)
        elif variant == "pour":  # tilt the bottle toward the held cup, pour, tilt back
            axis = np.cross(_Z, -flat)
            local_axis = track.rot.inv().apply(axis / np.linalg.norm(axis))
            theta = self.rng.uniform(0.8, 1.8)
            tilt = max(0.4, MIN_JERK_PEAK * theta / (self.rng.uniform(1.0, 3.0) * self.style.tempo))
            pour = max(0.5, duration - 2.0 * tilt)
            shift = -flat * self.rng.uniform(0.02, 0.06) - _Z * self.rng.uniform(0.0, 0.03)
            extra = self.rng.uniform(0.1, 0.3)
            for p, a, dt in (
                (base + shift, theta, tilt),
                (base + shift - 0.01 * flat, theta + extra, pour),
                (base, 0.0, tilt),
            ):
                points.append(p)
                angles.append(a * local_axis)
                knots.append(knots[-1] + dt)
        else:  # careful: slow via points near the work spot
            v = float(np.clip(v, lo, min(hi, 0.12)))
            radius = self.rng.uniform(0.03, 0.08)
            while knots[-1] < duration or len(points) < 3:
                p = base + self.rng.uniform(-radius, radius, size=3)
                knots.append(knots[-1] + max(0.25, float(np.linalg.norm(p - points[-1])) / v))
                points.append(p)
                angles.append(self.random_rotvec(0.0, 0.25))
            knots.append(knots[-1] + max(0.25, float(np.linalg.norm(base - points[-1])) / v))
            points.append(base)
            angles.append(np.zeros(3))
        pts = np.array(points)
        offset = pts - anchor
        dist = np.linalg.norm(offset, axis=1, keepdims=True)
        pts = np.where(
            dist < _MIN_SEPARATION_M,
            anchor + offset / np.maximum(dist, 1e-9) * _MIN_SEPARATION_M,
            pts,
        )
        pts[0] = base
        self.move(side, track.end, np.array(knots), pts, np.array(angles), 0.02)

    def handover(self, giver: Side | None) -> None:
        """``self_handover``: the hands come together fast, ease up, meet, then move apart
        at moderate speed (the whole episode labelled)."""
        c = self.config
        if giver is None:
            giver = (
                self.style.dominant
                if self.rng.random() < c.dominant_share
                else self.style.dominant.other
            )
        else:
            self.seek(giver)
        receiver = giver.other
        sep = self.u(c.handover_separation_m)
        now = {side: self.tracks[side].p for side in SIDES}
        if float(np.linalg.norm(now[Side.LEFT] - now[Side.RIGHT])) < c.handover_separation_m[0]:
            # hands too close to come together fast: move them apart first (null); a
            # fetched object is passed on straight from where it was picked up
            middle = np.array(
                [
                    self.style.rest_forward_m + self.rng.uniform(-0.03, 0.1),
                    self.rng.uniform(-0.08, 0.08),
                    self.style.rest_height_m + self.rng.uniform(0.0, 0.12),
                ]
            )
            targets = {}
            for side in SIDES:
                p = self.clip(
                    middle + np.array([self.rng.uniform(-0.05, 0.05), _Y_SIGN[side] * sep / 2, 0.0])
                )
                targets[side] = (p, None)
            self.reach_both(targets)
        t0 = self.begin()
        start = {side: self.tracks[side].p.copy() for side in SIDES}
        meet = start[giver] + self.rng.uniform(0.45, 0.65) * (start[receiver] - start[giver])
        meet = self.clip(
            meet + np.array([self.rng.uniform(0.0, 0.08), 0.0, self.rng.uniform(0.0, 0.08)])
        )
        gap = self.u(c.handover_contact_m)
        # the contact line: from the right hand to the left, levelled, slightly yawed
        line = start[Side.LEFT] - start[Side.RIGHT]
        line[2] *= 0.3
        line = Rotation.from_rotvec(self.rng.uniform(-0.2, 0.2) * _Z).apply(line)
        line /= max(float(np.linalg.norm(line)), 1e-9)
        ease = self.u(c.handover_ease_m)
        ease_speed = self.u(c.handover_ease_speed_m_s) * math.sqrt(self.style.tempo)
        fast_speed = float(
            np.clip(
                self.u(c.handover_approach_speed_m_s) * self.style.tempo,
                *c.handover_approach_speed_m_s,
            )
        )
        plan = {}
        for side in SIDES:
            target = meet + _Y_SIGN[side] * 0.5 * gap * line
            back = start[side] - target
            via = target + ease * back / max(float(np.linalg.norm(back)), 1e-9)
            plan[side] = (via, target)
        t_fast = max(
            MIN_JERK_PEAK * float(np.linalg.norm(plan[s][0] - start[s])) / fast_speed for s in SIDES
        )
        t_fast = max(t_fast, 0.2)
        t_ease = max(0.15, 1.75 * ease / ease_speed)  # v_via·T = 1.75·e: a monotone crawl
        for side in SIDES:
            via, target = plan[side]
            onset = abs(float(self.rng.normal(0.0, self.style.coupling_lag_s)))
            stretch = max(0.8, 1.0 + float(self.rng.normal(0.0, self.style.coupling_lag_s)))
            knots = np.array([0.0, t_fast, t_fast + t_ease]) * stretch
            inward = (target - via) / max(float(np.linalg.norm(target - via)), 1e-9)
            turn = (
                self.random_rotvec(0.1, 0.5) if side == receiver else self.random_rotvec(0.0, 0.2)
            )
            self.move(
                side,
                t0 + onset,
                knots,
                np.array([start[side], via, target]),
                np.array([np.zeros(3), 0.7 * turn, turn]),
                0.02,
                cap=0.2 * gap,  # the hands do not run into each other
                via_velocity={1: inward * ease_speed / stretch},  # ease up at the via point
            )
        t = self.sync() + self.dwell(c.handover_contact_s)  # contact: the object changes hands
        for track in self.tracks.values():
            track.hold_to(t)
        apart = self.u(c.handover_separation_m)
        centre = meet + np.array(
            [
                self.rng.uniform(-0.1, 0.05),
                self.rng.uniform(-0.08, 0.08),
                self.rng.uniform(-0.08, 0.05),
            ]
        )
        targets = {
            side: (self.clip(centre + _Y_SIGN[side] * 0.5 * apart * line), self.rest[side][1])
            for side in SIDES
        }
        self.reach_both(targets, peak=c.handover_apart_speed_m_s)
        self.mark(SELF_HANDOVER, self.sync())

    # ---- output ----------------------------------------------------------------------

    def plan_until(self, t: float) -> None:
        while self.label_end < t:
            self.activity()

    def labels_at(self, t: np.ndarray) -> list[str]:
        idx = np.searchsorted(np.array(self.label_ends), t, side="right")
        idx = np.minimum(idx, len(self.label_names) - 1)
        return [self.label_names[i] for i in idx]


# --------------------------------------------------------------------------------------
# Public operator


def _check_seed(seed: object) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


class ViaPointOperator:
    """A family-B simulated operator: deterministic in (style, seed, config).

    ``sample(t)`` evaluates the planned motion plus noise at any times; ``generate`` samples
    a recording at a nominal rate with timestamp jitter and dropped samples.
    """

    def __init__(
        self, style: ViaPointStyle, seed: int, config: ViaPointConfig | None = None
    ) -> None:
        self.style = style
        self.seed = _check_seed(seed)
        self.config = config if config is not None else ViaPointConfig()
        plan_seq, noise_seq, self._sample_seq = np.random.SeedSequence(self.seed).spawn(3)
        self._script = _Script(style, self.config, np.random.default_rng(plan_seq))
        noise_rng = np.random.default_rng(noise_seq)
        self._noise = {side: _HandNoise.build(noise_rng, style, self.config) for side in SIDES}

    @staticmethod
    def from_seed(seed: int, config: ViaPointConfig | None = None) -> ViaPointOperator:
        """An operator whose style and motion both come from ``seed``."""
        config = config if config is not None else ViaPointConfig()
        style_seq, motion_seq = np.random.SeedSequence(_check_seed(seed)).spawn(2)
        style = draw_style(config, np.random.default_rng(style_seq))
        return ViaPointOperator(style, int(motion_seq.generate_state(1)[0]), config)

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """Positions (n, 2, 3), quaternions (n, 2, 4) and labels at times ``t`` (s ≥ 0).

        Quaternions are sign-continuous along ``t`` as given (first one with w ≥ 0).
        """
        t = np.asarray(t, dtype=float).reshape(-1)
        self._script.plan_until(float(t.max()) + 1.0 if t.size else 1.0)
        pos = np.empty((t.size, 2, 3))
        quat = np.empty((t.size, 2, 4))
        for side in SIDES:
            p, q = self._script.tracks[side].pose(t)
            p, q = self._noise[side].apply(t, p, q)
            pos[:, side], quat[:, side] = p, _continuous(q)
        return pos, quat, self._script.labels_at(t)

    def generate(
        self,
        duration_s: float,
        rate_hz: float = 100.0,
        jitter: float = 0.0,
        drop_probability: float = 0.0,
    ) -> HandTrajectory:
        """A labelled recording of ``duration_s`` at ``rate_hz``.

        Sample i is taken at t_i = i/rate + ε_i, ε_i ~ N(0, (jitter/rate)²) clipped to
        ±0.49/rate (so t stays strictly increasing), the pose evaluated at that t; each
        sample is then dropped with ``drop_probability`` (the first is always kept).
        The same call gives the same recording.
        """
        rng = np.random.default_rng(self._sample_seq)
        t = sample_times(duration_s, rate_hz, jitter, drop_probability, rng)
        pos, quat, labels = self.sample(t)
        return HandTrajectory.from_arrays(t, pos, quat, labels)


def _continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternion signs so consecutive ones have a non-negative dot product."""
    q = q.copy()
    if q.shape[0] == 0:
        return q
    if q[0, 3] < 0.0:
        q[0] = -q[0]
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    flips = np.cumprod(np.where(dots < 0.0, -1.0, 1.0))
    q[1:] *= flips[:, None]
    return q


# --------------------------------------------------------------------------------------
# Dataset writer


def generate_dataset_b(
    out_dir: str | os.PathLike[str],
    operators: int,
    minutes: float,
    seed: int,
    rate_hz: float = 100.0,
    jitter: float = 0.0,
    drop_probability: float = 0.0,
    config: ViaPointConfig | None = None,
) -> list[Path]:
    """Write ``operator_000.csv``, ... (one family-B operator each) and ``manifest.json``.

    Operator i's style is drawn from ``SeedSequence([seed, i])`` (first child) and its
    motion seed from the second child. The manifest holds the config, one record per
    operator (id, file, seed, style, duration_s, rate_hz, samples, class_counts) and the
    totals. Returns the CSV paths in operator order.
    """
    config = config if config is not None else ViaPointConfig()
    return write_family_dataset(
        out_dir, operators, minutes, seed, rate_hz, jitter, drop_probability,
        family=FAMILY, generator=GENERATOR, config=config, draw_style=draw_style,
        make_operator=ViaPointOperator,
    )  # fmt: skip
