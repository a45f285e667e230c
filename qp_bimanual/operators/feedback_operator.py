"""Simulated operators, family C: stochastic optimal feedback control and a task grammar.

A third, independently designed generator of labelled two-hand motion (SPEC sections 2,
3, 9) for training and, above all, held-out evaluation of the action classifier. It
shares no motion code with family A (:mod:`.submovement_operator`) or family B
(:mod:`.via_point_operator`); only the label strings, the hand indices, the trajectory
container and the dataset writer are common. Labels follow docs/classifier/labelling.md.

Motion model (Todorov & Jordan 2002; Todorov 2005; Liu & Todorov 2007)
---------------------------------------------------------------------
* **Plant**, per hand and axis: a unit point mass driven through a first-order
  muscle-like filter, x = [p, v, f], ṗ = v, v̇ = f / m, ḟ = (u − f) / τ (m = 1 kg),
  discretised exactly (matrix exponential) at ``internal_rate_hz``.
* **Movements** are finite-horizon LQR problems: reach x* = [p*, 0, 0] in N steps,
  minimising (x_N − x*)ᵀQ_f(x_N − x*) + Σ r·u_k². The Riccati recursion depends only on
  the steps to go s, so one table L[s] per operator serves every movement; step k of an
  N-step movement applies u = −L[N − k](x̂ − x*). After the horizon a steady-state
  (DARE) postural gain holds the target; a stiffer one holds a "still" hand. A new
  target issued mid-movement simply restarts the schedule from the current state (online
  correction, e.g. the "ease up" of a handover).
* **Noise** (Todorov 2005): signal-dependent motor noise u + σ_m·|u|·ε₁ + σ_a·ε₂;
  sensory noise on the observed position and velocity.
* **Delayed estimation**: the controller sees y_j = H x_j + v only d steps late. A
  Kalman filter (steady-state gain from the DARE, process noise = the operator's motor
  noise at a typical 3 N/kg command) estimates the delayed state z_{k−d};
  the current estimate is predicted with the efference copy,
  x̂_k = A^d z_{k−d} + S_k, S_{k+1} = A S_k + B u_k − A^d B u_{k−d}. Noise is therefore
  corrected one delay late, which gives noisy, asymmetric bell-shaped speed profiles and
  corrective submovements near the target.
* **Bimanual coupling** (Diedrichsen 2007): during a joint carry the controller works in
  task coordinates c = (p_L + p_R)/2 (the object's centre, which moves) and
  d = p_R − p_L (relative position, held by the stiff gain); u_L = u_c − u_d/2,
  u_R = u_c + u_d/2, so an error of one hand is corrected by both. The rigid object also
  couples the hands' tremor: its differential part is attenuated to
  ``carry_tremor_coupling`` while both grip.
* **Orientation**: per hand a world-frame rotation vector r relative to a reference
  orientation, q = exp(r)·q_ref, under damped second-order feedback
  r̈ = ω²(r* − r) − 2ζω ṙ (discretised exactly, one IIR filter), with signal-dependent
  noise ∝ the nominal rotation speed fed through the same loop.
* **Output noise**, added to every sample: tremor = band-pass Gaussian noise (a digital
  resonator, poles r·e^{±iθ}, driven by white noise; one 8–12 Hz component and, for some
  operators, a 4–8 Hz one), slow drift (Ornstein–Uhlenbeck), white tracker noise, and
  orientation tremor of RMS angle amplitude / lever. "Still" operators have exactly zero
  noise of any kind, and their still hands are exactly still (as a tracker on a resting
  hand or a robot end effector reports).

The simulation runs on a fixed internal grid; samples are interpolated linearly
(positions, rotation vectors) at the requested times.

Task grammar (a semi-Markov episode model over a shuffled task deck)
--------------------------------------------------------------------
A session is a sequence of *tasks* drawn from a shuffled deck (one deck holds every
labelled task kind at least once, dominant-hand kinds more often; a new deck is shuffled
when one is used up). Between tasks a semi-Markov chain of idle episodes (rest with a
fidget, independent fiddling with both hands, reposition) runs, its next state and its
lognormal (heavy-tailed) sojourn depending on the task just done. A reach task is
followed by a task using the fetched tool with probability ``fetch_and_use_share``.
Only the starred phase carries the label; everything else is ``null``:

======================  ================================================================
task                    phases
======================  ================================================================
hold-and-work           holder and worker move to the work spot, grasp; *the holder h
(screw a cap, slice,    is still (stiff hold) while the worker performs strokes near it,
spread, hammer/tap,     pauses between strokes included*, release, withdraw. Label
write, careful work)    ``<h>_hand_fixed``.
reach (cup, tool,       the other hand is still; *hand h reaches out fast, forward or
switch)                 sideways on its own side*, grasp dwell, bring back / put down at
                        moderate speed; 1–2 reaches. Label ``<h>_hand_seeking``.
pass a tool             hands apart (if too close); *both come together fast, ease up
                        (mid-movement retarget), meet, dwell, move apart at moderate
                        speed and stop*. Label ``self_handover``.
carry a tray, lift a    both hands approach the object and grasp; *2–4 legs of joint
pot, turn a box         rigid motion (task-space control), pauses < 0.5 s between
                        legs*, release, withdraw. Label ``fixed_offset``.
rest / fiddle /         idle episodes between tasks, all ``null``.
reposition
======================  ================================================================

Configuration (:class:`FeedbackConfig`, population ranges; units in the field names)
------------------------------------------------------------------------------------
=================================  ==============  =========================================
field                              default         source / reason
=================================  ==============  =========================================
``internal_rate_hz``               250 Hz          simulation grid (Todorov 2005 uses 10 ms;
                                                   finer keeps tremor below Nyquist)
``actuator_tau_s``                 0.04–0.06 s     muscle activation filter, Todorov & Jordan
                                                   2002; Todorov 2005 (τ = 40 ms)
``sensory_delay_s``                0.05–0.15 s     proprioceptive / visual loop delays
                                                   (Todorov 2005: 50 ms; Keele & Posner
                                                   1968: ~100+ ms visual)
``motor_noise_sdn``                0.05–0.25       signal-dependent noise coefficient (Harris
                                                   & Wolpert 1998; Todorov 2005)
``motor_noise_additive_m_s2``      0.005–0.03      small constant motor noise (Todorov 2005)
``sensory_noise_pos_m``            0.5–3 mm        proprioceptive position acuity (van Beers
                                                   et al. 2002)
``sensory_noise_vel_m_s``          0.005–0.03 m/s  velocity sense noise (design, same order)
``tempo``                          ×0.5–×2         invariance range (brief), log-uniform
``body_scale``                     ×0.8–×1.25      invariance range (brief): workspace scale
``rest_separation_m``              0.3–0.55 m      hands at rest ~ shoulder width (design);
                                                   invariance range 0.1–0.6 m (brief)
``hold_separation_m``              0.1–0.45 m      invariance range (brief), < rest
                                                   separation (labelling standard)
``wide_careful_share``             0.3             holds 0.3–0.45 m apart with slow work
                                                   (< 0.1 m/s), brief
``work_speed_m_s``                 0.03–0.5 m/s    invariance range (brief), peak stroke
                                                   speed, log-uniform
``seek_distance_m``                0.15–0.6 m      arm reach (brief)
``seek_peak_speed_m_s``            0.6–1.5 m/s     reaching peak speeds (Morasso 1981;
                                                   Atkeson & Hollerbach 1985)
``moderate_speed_ratio``           0.35–0.55       approach / return speed relative to the
                                                   operator's own reaches (labelling rule)
``handover_speed_m_s``             0.35–0.9 m/s    "come together fast" (SPEC §2)
``carry_speed_m_s``                0.15–0.5 m/s    carrying an object with both hands
                                                   (design; slower than free reaches)
``carry_width_m``                  0.15–0.5 m      object sizes; invariance range (brief)
``carry_tremor_coupling``          0.25            differential tremor left through a rigid
                                                   grip (design)
``tremor_rms_m``                   0–4 mm          physiological tremor is sub-mm (Elble &
                                                   Koller 1990); the upper part stands for
                                                   tracker jitter / pathological tremor
``tremor_band_hz``                 8–12 Hz         physiological tremor (Elble & Koller 1990)
``low_tremor_band_hz``, share      4–8 Hz, 0.3     enhanced / essential tremor band
                                                   (Deuschl, Bain & Brin 1998)
``tremor_bandwidth_hz``            1–3 Hz          resonator bandwidth (tremor spectra are
                                                   peaked, not sinusoidal; Elble 1996)
``drift_rms_m``                    0–3 mm          slow postural drift (design)
``drift_corner_hz``                0.02–0.2 Hz     drift corner frequency (design)
``tracker_noise_m``                0–0.5 mm        optical / IMU tracker white noise
                                                   (vendor specs, sub-mm)
``tremor_lever_m``                 0.15–0.3 m      angle = amplitude / lever (forearm length)
``rotation_natural_hz``            0.6–1.5 Hz      wrist rotation loop bandwidth (design)
``rotation_damping``               0.6–0.95        slightly under-damped wrist (design)
``still_operator_share``           0.15            exactly still operators (brief)
``left_handed_share``              0.25            oversampled (population ≈ 0.1,
                                                   Papadatou-Pastou et al. 2020)
``dominant_share``                 0.75            dominant hand does most seeking and
                                                   working (Guiard 1987, kinematic chain)
``fetch_and_use_share``            0.35            reach followed by using the tool (design)
``rest_median_s``, ``_sigma``      0.6 s, 0.7      lognormal idle sojourns (heavy-ish tail;
                                                   design)
(work task time)                   9 s / √tempo    lognormal σ 0.6, 3–24 s: a lid, a slice, a
                                                   note take seconds to tens (design)
=================================  ==============  =========================================

Everything random flows from one seed: ``FeedbackOperator(style, seed)`` is deterministic,
and :func:`generate_dataset_c` draws operator i's style from ``SeedSequence([seed, i])``.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import scipy.linalg
from scipy.signal import lfilter
from scipy.spatial.transform import Rotation

from qp_bimanual.actions import ACTION_LABELS, NULL_LABEL
from qp_bimanual.errors import ConfigError
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.input.trajectory_file import HandTrajectory
from qp_bimanual.operators.dataset import (  # noqa: F401  (re-exported)
    MANIFEST_NAME,
    sample_times,
    write_family_dataset,
)

FAMILY = "C"
GENERATOR = "feedback_control"

FIXED_OFFSET = "fixed_offset"
SELF_HANDOVER = "self_handover"
HAND_FIXED: dict[Side, str] = {side: f"{side.label}_hand_fixed" for side in SIDES}
"""``<side>_hand_fixed``: that hand holds still while the other one works."""
HAND_SEEKING: dict[Side, str] = {side: f"{side.label}_hand_seeking" for side in SIDES}
"""``<side>_hand_seeking``: that hand reaches out fast while the other one is still."""

MASS_KG = 1.0
"""Point mass of the hand model (normalised; gains scale with it)."""
LQR_EFFORT = 1e-7
"""Effort weight r of the movement cost [1/(N/kg)²] against Q_f = diag(1, 0.1², 0.01²)."""
TERMINAL_WEIGHTS = (1.0, 0.1**2, 0.01**2)
"""Terminal cost on position [1/m²], velocity [s²/m²] and force [per (N/kg)²]."""
POSTURE_BANDWIDTH_HZ = 2.5
"""Closed-loop bandwidth of the ordinary postural hold after a movement."""
STILL_BANDWIDTH_HZ = 5.0
"""Closed-loop bandwidth of the stiff hold of a still hand and of the carry's d channel."""
PEAK_RATIO = 1.6
"""Peak speed of a noise-free LQR movement in units of D/T (measured for these costs:
1.4–1.74 over τ = 40–60 ms and T = 0.2–2 s; peak at T/2 without noise)."""
MAX_MOVE_S = 3.0
"""Longest movement horizon [s]; the gain table covers it."""
SIM_MARGIN_S = 2.0
"""Extra simulated time beyond the last requested sample [s]."""


# --------------------------------------------------------------------------------------
# Configuration


@dataclass(frozen=True)
class FeedbackConfig:
    """Population ranges of family C (units in the field names; see the module table)."""

    internal_rate_hz: float = 250.0
    actuator_tau_s: tuple[float, float] = (0.04, 0.06)
    sensory_delay_s: tuple[float, float] = (0.05, 0.15)
    motor_noise_sdn: tuple[float, float] = (0.05, 0.25)
    motor_noise_additive_m_s2: tuple[float, float] = (0.005, 0.03)
    sensory_noise_pos_m: tuple[float, float] = (0.5e-3, 3e-3)
    sensory_noise_vel_m_s: tuple[float, float] = (0.005, 0.03)
    tempo: tuple[float, float] = (0.5, 2.0)
    body_scale: tuple[float, float] = (0.8, 1.25)
    rest_separation_m: tuple[float, float] = (0.3, 0.55)
    hold_separation_m: tuple[float, float] = (0.1, 0.45)
    wide_careful_share: float = 0.3
    work_speed_m_s: tuple[float, float] = (0.03, 0.5)
    seek_distance_m: tuple[float, float] = (0.15, 0.6)
    seek_peak_speed_m_s: tuple[float, float] = (0.6, 1.5)
    moderate_speed_ratio: tuple[float, float] = (0.35, 0.55)
    handover_speed_m_s: tuple[float, float] = (0.35, 0.9)
    carry_speed_m_s: tuple[float, float] = (0.15, 0.5)
    carry_width_m: tuple[float, float] = (0.15, 0.5)
    carry_tremor_coupling: float = 0.25
    tremor_rms_m: tuple[float, float] = (0.0, 4e-3)
    tremor_band_hz: tuple[float, float] = (8.0, 12.0)
    low_tremor_band_hz: tuple[float, float] = (4.0, 8.0)
    low_tremor_share: float = 0.3
    tremor_bandwidth_hz: tuple[float, float] = (1.0, 3.0)
    drift_rms_m: tuple[float, float] = (0.0, 3e-3)
    drift_corner_hz: tuple[float, float] = (0.02, 0.2)
    tracker_noise_m: tuple[float, float] = (0.0, 0.5e-3)
    tremor_lever_m: tuple[float, float] = (0.15, 0.3)
    rotation_natural_hz: tuple[float, float] = (0.6, 1.5)
    rotation_damping: tuple[float, float] = (0.6, 0.95)
    still_operator_share: float = 0.15
    left_handed_share: float = 0.25
    dominant_share: float = 0.75
    fetch_and_use_share: float = 0.35
    rest_median_s: float = 0.6
    rest_sigma: float = 0.7

    def __post_init__(self) -> None:
        rate = _number("internal_rate_hz", self.internal_rate_hz)
        if not 100.0 <= rate <= 2000.0:
            raise ConfigError(f"internal_rate_hz must lie in [100, 2000] Hz, got {rate!r}")
        nonneg = {"tremor_rms_m", "drift_rms_m", "tracker_noise_m"}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in _SHARES:
                share = _number(f.name, value)
                if not 0.0 <= share <= 1.0:
                    raise ConfigError(f"{f.name} must lie in [0, 1], got {value!r}")
            elif f.name in ("rest_median_s", "rest_sigma"):
                if not _number(f.name, value) > 0.0:
                    raise ConfigError(f"{f.name} must be positive, got {value!r}")
            elif f.name != "internal_rate_hz":
                _check_range(f.name, value, allow_zero=f.name in nonneg)
        if self.hold_separation_m[0] < 0.05:
            raise ConfigError(
                f"hold_separation_m must start at >= 0.05 m, got {self.hold_separation_m!r}"
            )
        if self.seek_peak_speed_m_s[0] <= self.work_speed_m_s[0]:
            raise ConfigError("seek_peak_speed_m_s must exceed work_speed_m_s at the low end")
        if self.moderate_speed_ratio[1] >= 1.0:
            raise ConfigError(
                f"moderate_speed_ratio must stay below 1, got {self.moderate_speed_ratio!r}"
            )

    def as_record(self) -> dict[str, object]:
        """JSON-able dict of every field (tuples as lists)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


_SHARES = (
    "wide_careful_share",
    "carry_tremor_coupling",
    "low_tremor_share",
    "still_operator_share",
    "left_handed_share",
    "dominant_share",
    "fetch_and_use_share",
)


def _number(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(float(value)):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    return float(value)


def _check_range(name: str, value: object, allow_zero: bool) -> None:
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ConfigError(f"{name} must be a (low, high) pair, got {value!r}")
    lo, hi = (_number(name, v) for v in value)
    if lo > hi:
        raise ConfigError(f"{name} must have low <= high, got {value!r}")
    if lo < 0.0 or (lo == 0.0 and not allow_zero):
        raise ConfigError(f"{name} must be {'>= 0' if allow_zero else 'positive'}, got {value!r}")


# --------------------------------------------------------------------------------------
# Per-operator style


@dataclass(frozen=True)
class FeedbackStyle:
    """One simulated person, drawn from a :class:`FeedbackConfig` (units in the names)."""

    dominant: str  # "left" or "right"
    still: bool
    tempo: float
    body_scale: float
    actuator_tau_s: float
    sensory_delay_s: float
    motor_noise_sdn: float
    motor_noise_additive_m_s2: float
    sensory_noise_pos_m: float
    sensory_noise_vel_m_s: float
    rest_separation_m: float
    seek_peak_speed_m_s: float
    moderate_speed_ratio: float
    handover_speed_m_s: float
    carry_speed_m_s: float
    tremor_rms_m: float
    tremor_hz: float
    low_tremor_hz: float
    low_tremor_fraction: float
    tremor_bandwidth_hz: float
    drift_rms_m: float
    drift_corner_hz: float
    tracker_noise_m: float
    tremor_lever_m: float
    rotation_natural_hz: float
    rotation_damping: float

    @property
    def dominant_side(self) -> Side:
        return Side.LEFT if self.dominant == "left" else Side.RIGHT

    def as_record(self) -> dict[str, object]:
        """JSON-able dict of every field."""
        return asdict(self)


def draw_style(config: FeedbackConfig, rng: np.random.Generator) -> FeedbackStyle:
    """Draw one operator: uniform in each range (log-uniform for tempo and scale-free
    quantities); noise amplitudes skewed towards small values (u² on the range)."""

    def uni(r: tuple[float, float]) -> float:
        return float(rng.uniform(r[0], r[1]))

    def loguni(r: tuple[float, float]) -> float:
        return float(math.exp(rng.uniform(math.log(r[0]), math.log(r[1]))))

    def skewed(r: tuple[float, float]) -> float:
        return float(r[0] + (r[1] - r[0]) * rng.random() ** 2)

    dominant = "left" if rng.random() < config.left_handed_share else "right"
    still = bool(rng.random() < config.still_operator_share)
    tempo = loguni(config.tempo)
    scale = loguni(config.body_scale)
    low_share = rng.random() < config.low_tremor_share
    tremor = 0.0 if still else skewed(config.tremor_rms_m)
    return FeedbackStyle(
        dominant=dominant,
        still=still,
        tempo=tempo,
        body_scale=scale,
        actuator_tau_s=uni(config.actuator_tau_s),
        sensory_delay_s=uni(config.sensory_delay_s),
        motor_noise_sdn=0.0 if still else uni(config.motor_noise_sdn),
        motor_noise_additive_m_s2=0.0 if still else uni(config.motor_noise_additive_m_s2),
        sensory_noise_pos_m=0.0 if still else loguni(config.sensory_noise_pos_m),
        sensory_noise_vel_m_s=0.0 if still else loguni(config.sensory_noise_vel_m_s),
        rest_separation_m=float(np.clip(uni(config.rest_separation_m) * scale, 0.25, 0.6)),
        seek_peak_speed_m_s=uni(config.seek_peak_speed_m_s),
        moderate_speed_ratio=uni(config.moderate_speed_ratio),
        handover_speed_m_s=uni(config.handover_speed_m_s),
        carry_speed_m_s=uni(config.carry_speed_m_s),
        tremor_rms_m=tremor,
        tremor_hz=uni(config.tremor_band_hz),
        low_tremor_hz=uni(config.low_tremor_band_hz),
        low_tremor_fraction=float(rng.uniform(0.2, 0.6)) if low_share else 0.0,
        tremor_bandwidth_hz=uni(config.tremor_bandwidth_hz),
        drift_rms_m=0.0 if still else skewed(config.drift_rms_m),
        drift_corner_hz=loguni(config.drift_corner_hz),
        tracker_noise_m=0.0 if still else skewed(config.tracker_noise_m),
        tremor_lever_m=uni(config.tremor_lever_m),
        rotation_natural_hz=uni(config.rotation_natural_hz),
        rotation_damping=uni(config.rotation_damping),
    )


# --------------------------------------------------------------------------------------
# Control: plant, LQR gains, estimator


@dataclass(frozen=True)
class _Plant:
    """Discrete per-axis plant x = [p, v, f] and the controller/estimator gains."""

    A: np.ndarray  # (3, 3)
    B: np.ndarray  # (3,)
    table: np.ndarray  # (S+1, 3): movement gain rows by steps to go (row 0 unused)
    posture: np.ndarray  # (3,)
    stiff: np.ndarray  # (3,)
    kalman: np.ndarray  # (3, 2)

    @staticmethod
    def build(style: FeedbackStyle, dt: float) -> _Plant:
        tau = style.actuator_tau_s
        ac = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0 / MASS_KG], [0.0, 0.0, -1.0 / tau]])
        bc = np.array([0.0, 0.0, 1.0 / tau])
        aug = np.zeros((4, 4))
        aug[:3, :3], aug[:3, 3] = ac * dt, bc * dt
        e = scipy.linalg.expm(aug)
        A, B = e[:3, :3], e[:3, 3]
        A[0, 0], A[1:, 0] = 1.0, 0.0  # exact integrator column (holds stay exact)
        steps = int(round(MAX_MOVE_S / dt))
        qf = np.diag(TERMINAL_WEIGHTS)
        table = np.zeros((steps + 1, 3))
        P = qf
        for s in range(1, steps + 1):  # Riccati recursion backwards from the horizon
            pb = P @ B
            gain = (pb @ A) / (LQR_EFFORT + B @ pb)
            table[s] = gain
            P = A.T @ P @ (A - np.outer(B, gain))
            P = 0.5 * (P + P.T)
        posture = _dare_gain(A, B, POSTURE_BANDWIDTH_HZ)
        stiff = _dare_gain(A, B, STILL_BANDWIDTH_HZ)
        h = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        sp = max(style.sensory_noise_pos_m, 1e-3)
        sv = max(style.sensory_noise_vel_m_s, 0.01)
        # process noise of the estimator's model: the operator's own motor noise at a
        # typical command (3 N/kg), so the filter trusts the senses accordingly
        su = max(style.motor_noise_sdn, 0.05) * 3.0 + max(style.motor_noise_additive_m_s2, 0.005)
        wq = np.outer(B, B) * su**2 + np.diag([1e-12, 1e-10, 1e-8])
        pk = scipy.linalg.solve_discrete_are(A.T, h.T, wq, np.diag([sp**2, sv**2]))
        kalman = pk @ h.T @ np.linalg.inv(h @ pk @ h.T + np.diag([sp**2, sv**2]))
        return _Plant(A, B, table, posture, stiff, kalman)


def _dare_gain(A: np.ndarray, B: np.ndarray, bandwidth_hz: float) -> np.ndarray:
    """Steady-state LQR gain with Q = diag(ω⁴, ω², 0)·r₀: a closed loop near ω = 2π·bw."""
    w = 2.0 * math.pi * bandwidth_hz
    q = np.diag([w**4, 2.0 * w**2, 0.0])
    P = scipy.linalg.solve_discrete_are(A, B[:, None], q, np.array([[1.0]]))
    return (B @ P @ A) / (1.0 + B @ P @ B)


# column layout of the simulated state: hand * 3 + axis (6 columns)
_TO_TASK = np.zeros((6, 6))  # X @ _TO_TASK: columns 0-2 = c = (L+R)/2, 3-5 = d = R-L
_TO_TASK[0:3, 0:3] = 0.5 * np.eye(3)
_TO_TASK[3:6, 0:3] = 0.5 * np.eye(3)
_TO_TASK[0:3, 3:6] = -np.eye(3)
_TO_TASK[3:6, 3:6] = np.eye(3)
_FROM_TASK = np.linalg.inv(_TO_TASK)  # u_task @ _FROM_TASK: u_L = u_c - u_d/2, u_R = u_c + u_d/2


# --------------------------------------------------------------------------------------
# Plan: commands per channel, labels, still intervals


@dataclass
class _Command:
    """From time t0 channel ``group`` (0/1: left/right, or c/d inside a carry) tracks
    ``target`` (3,) or (m, 3) samples on the grid; ``steps`` > 0: a movement horizon."""

    t0: float
    group: int
    target: np.ndarray
    steps: int
    gain: str  # "move", "posture" or "stiff"


@dataclass
class _Plan:
    commands: list[_Command]
    task_commands: list[_Command]
    coupled: list[tuple[float, float]]
    labels: list[tuple[float, float, str]]
    still: list[tuple[int, float, float]]
    rot: list[tuple[int, float, np.ndarray]]
    end: float
    episodes: list[tuple[float, float, str, int]]  # (start, end, task kind, lead side)


class _Planner:
    """Semi-Markov task grammar; emits commands, labels and still intervals in time."""

    def __init__(self, style: FeedbackStyle, config: FeedbackConfig, rng: np.random.Generator):
        self.s, self.c, self.rng = style, config, rng
        k = style.body_scale
        self.dom = style.dominant_side
        self.centre = np.array([0.32, 0.0, -0.28]) * k  # rest centre [m]
        self.work = np.array([0.40, 0.0, -0.18]) * k  # work-zone centre [m]
        self.reach = 0.72 * k  # reach envelope from the shoulder [m]
        self.rest = {
            side: self.centre + np.array([0.0, _sign(side) * style.rest_separation_m / 2, 0.0])
            for side in SIDES
        }
        self.pos = {side: self.rest[side].copy() for side in SIDES}
        self.busy = {side: 0.0 for side in SIDES}
        self.rv = {side: np.zeros(3) for side in SIDES}
        self.plan = _Plan([], [], [], [], [], [], 0.0, [])
        for side in SIDES:
            self.plan.commands.append(_Command(0.0, int(side), self.pos[side].copy(), 0, "posture"))
            self.plan.rot.append((int(side), 0.0, np.zeros(3)))
        self.t = 0.5
        self.deck: list[tuple[str, Side]] = []
        self.decks = 0
        self.last = "rest"
        self.pending: tuple[str, Side] | None = None

    # ---- primitives ------------------------------------------------------------------
    def tempo_s(self, seconds: float) -> float:
        return seconds / self.s.tempo

    def lognormal(self, median: float, sigma: float, lo: float, hi: float) -> float:
        return float(np.clip(median * math.exp(sigma * self.rng.standard_normal()), lo, hi))

    def duration(self, distance: float, peak_speed: float, lo: float = 0.15) -> float:
        """Movement horizon T for a peak speed (≈ PEAK_RATIO·D/T)."""
        return float(np.clip(PEAK_RATIO * distance / max(peak_speed, 1e-3), lo, MAX_MOVE_S))

    def move(self, side: Side, target: np.ndarray, T: float, t0: float | None = None) -> float:
        t0 = self.t if t0 is None else t0
        dt = 1.0 / self.c.internal_rate_hz
        steps = max(1, int(round(T / dt)))
        self.plan.commands.append(_Command(t0, int(side), target.copy(), steps, "move"))
        self.pos[side] = target.copy()
        self.busy[side] = max(self.busy[side], t0 + steps * dt)
        return t0 + steps * dt

    def moderate(self, side: Side, target: np.ndarray, t0: float | None = None) -> float:
        d = float(np.linalg.norm(target - self.pos[side]))
        v = self.s.seek_peak_speed_m_s * self.s.moderate_speed_ratio * self.rng.uniform(0.8, 1.1)
        v = min(v * math.sqrt(self.s.tempo), 0.6)
        return self.move(side, target, self.duration(d, v, 0.3), t0)

    def hold(self, side: Side, t0: float, t1: float, stiff: bool = True) -> None:
        """Hand is still by role in [t0, t1): stiff hold (and exactly still if noiseless)."""
        gain = "stiff" if stiff else "posture"
        self.plan.commands.append(_Command(t0, int(side), self.pos[side].copy(), 0, gain))
        self.plan.still.append((int(side), t0, t1))
        self.plan.commands.append(_Command(t1, int(side), self.pos[side].copy(), 0, "posture"))

    def label(self, t0: float, t1: float, label: str) -> None:
        self.plan.labels.append((t0, t1, label))

    def rotate(self, side: Side, t0: float, rv: np.ndarray) -> None:
        self.rv[side] = rv.copy()
        self.plan.rot.append((int(side), t0, rv.copy()))

    def settle(self, pause: float = 0.25) -> None:
        """Advance time until both hands have finished moving, plus ``pause`` [s]."""
        self.t = max(self.t, max(self.busy.values()) + self.tempo_s(pause))

    def clip_reach(self, side: Side, p: np.ndarray) -> np.ndarray:
        shoulder = np.array([0.0, _sign(side) * 0.18 * self.s.body_scale, 0.0])
        r = p - shoulder
        n = float(np.linalg.norm(r))
        return shoulder + r * min(1.0, self.reach / n) if n > 0 else p

    # ---- grammar ---------------------------------------------------------------------
    def plan_until(self, t_end: float) -> _Plan:
        while self.t < t_end:
            task = self.pending if self.pending is not None else self.next_task()
            self.pending = None
            kind, side = task
            t0 = self.t
            getattr(self, f"task_{kind}")(side)
            t1 = max(self.t, max(self.busy.values()))
            self.idle()
            self.plan.episodes.append((t0, t1, kind, int(side)))
            self.plan.episodes.append((t1, self.t, "idle", -1))
        self.plan.end = self.t
        return self.plan

    def next_task(self) -> tuple[str, Side]:
        if not self.deck:
            d, n = self.dom, self.dom.other
            deck = [("work", d), ("work", n), ("seek", d), ("seek", n), ("handover", d)]
            deck += [("carry", d)]  # the first deck: one task per label
            if self.decks > 0:
                deck += [("work", d), ("seek", d)]
                for kind in ("work", "work", "handover", "carry"):  # extra draws
                    if self.rng.random() < 0.5:
                        lead = d if self.rng.random() < self.c.dominant_share else n
                        deck.append((kind, lead))
            self.decks += 1
            order = self.rng.permutation(len(deck))
            self.deck = [deck[i] for i in order]
        return self.deck.pop()

    def idle(self) -> None:
        """Semi-Markov idle chain between tasks (state probabilities depend on the task)."""
        probs = {
            "carry": (0.6, 0.1, 0.3),
            "work": (0.4, 0.15, 0.45),
            "seek": (0.3, 0.1, 0.6),
            "handover": (0.4, 0.2, 0.4),
        }.get(self.last, (0.4, 0.2, 0.4))
        state = ("rest", "fiddle", "reposition")[int(self.rng.choice(3, p=probs))]
        if self.rng.random() < 0.6:  # straight on to the next task
            state = "none"
        if self.last == "seek" and self.pending is not None:
            state = "none"
        if state == "rest":
            self.idle_rest()
        elif state == "fiddle":
            self.idle_fiddle()
        elif state == "reposition":
            self.idle_reposition()
        self.settle(0.2)

    def idle_reposition(self) -> None:
        self.settle(0.1)
        lag = 0.0
        for side in self.rng.permutation(2):
            side = Side(int(side))
            if float(np.linalg.norm(self.pos[side] - self.rest[side])) < 0.05:
                continue
            jitter = self.rng.normal(0.0, 0.02, 3) * self.s.body_scale
            self.moderate(side, self.rest[side] + jitter, self.t + lag)
            lag += self.tempo_s(float(self.rng.uniform(0.1, 0.5)))

    def idle_rest(self) -> None:
        self.idle_reposition()
        self.settle(0.2)
        sojourn = self.tempo_s(self.lognormal(self.c.rest_median_s, self.c.rest_sigma, 0.4, 12))
        t0 = self.t
        if self.rng.random() < 0.4:  # one small, slow fidget
            side = Side(int(self.rng.integers(2)))
            home = self.pos[side].copy()
            off = self.rng.normal(0.0, 1.0, 3)
            off *= float(self.rng.uniform(0.01, 0.03)) / np.linalg.norm(off)
            ta = t0 + sojourn * float(self.rng.uniform(0.1, 0.5))
            T = self.duration(float(np.linalg.norm(off)), float(self.rng.uniform(0.03, 0.08)))
            tb = self.move(side, home + off, T, ta)
            self.move(side, home, T, tb + self.tempo_s(0.2))
        self.t = t0 + sojourn

    def idle_fiddle(self) -> None:
        """Both hands move independently (uncorrelated timing and directions): null."""
        self.settle(0.1)
        t0 = self.t
        span = self.tempo_s(self.lognormal(2.0, 0.5, 1.0, 8.0))
        for side in SIDES:
            t = t0 + float(self.rng.uniform(0.0, 0.4))
            while t < t0 + span:
                off = self.rng.normal(0.0, 1.0, 3)
                off *= float(self.rng.uniform(0.03, 0.12)) * self.s.body_scale / np.linalg.norm(off)
                target = self.clip_reach(side, self.rest[side] + off)
                d = float(np.linalg.norm(target - self.pos[side]))
                v = float(self.rng.uniform(0.08, 0.3))
                t = self.move(side, target, self.duration(d, v, 0.25), t)
                t += self.tempo_s(float(self.rng.uniform(0.05, 0.6)))
        self.t = max(self.busy.values())

    def task_work(self, worker: Side) -> None:
        """Hold-and-work: the other hand is held still while ``worker`` makes strokes."""
        rng, s = self.rng, self.s
        holder = worker.other
        self.last = "work"
        self.settle(0.15)
        wide = rng.random() < self.c.wide_careful_share
        max_sep = min(self.c.hold_separation_m[1], s.rest_separation_m - 0.03)
        if wide and max_sep > 0.3:
            sep = min(float(rng.uniform(0.35, self.c.hold_separation_m[1])), max_sep)
            activity = "careful"
        else:
            sep = float(rng.uniform(self.c.hold_separation_m[0], max(max_sep, 0.12)))
            activity = ("screw", "slice", "spread", "hammer", "write", "careful")[
                int(rng.integers(6))
            ]
        hs, ws = _sign(holder), _sign(worker)
        hold_spot = self.work + np.array(
            [
                rng.uniform(-0.04, 0.06),
                hs * sep / 2 + rng.uniform(-0.03, 0.03),
                rng.uniform(-0.05, 0.03),
            ]
        )
        u = np.array([rng.uniform(-0.3, 0.3), ws * rng.uniform(0.6, 1.0), rng.uniform(0.0, 0.7)])
        spot = hold_spot + sep * u / np.linalg.norm(u)
        t_h = self.moderate(holder, hold_spot)
        t_w = self.moderate(worker, spot, self.t + self.tempo_s(float(rng.uniform(0.0, 0.3))))
        rot0 = {side: self.rv[side].copy() for side in SIDES}
        t = max(t_h, t_w) + self.tempo_s(self.lognormal(0.35, 0.4, 0.15, 1.0))
        # working strokes
        v_lo, v_hi = self.c.work_speed_m_s
        if activity == "careful":
            v_hi = min(v_hi, 0.1)
        elif activity == "write":
            v_hi = min(v_hi, 0.15)
        v = float(math.exp(rng.uniform(math.log(v_lo), math.log(max(v_hi, v_lo)))))
        amp = {
            "screw": (0.015, 0.03),
            "slice": (0.04, 0.12),
            "spread": (0.03, 0.10),
            "hammer": (0.03, 0.10),
            "write": (0.01, 0.03),
            "careful": (0.02, 0.06),
        }[activity]
        axis = {
            "slice": np.array([1.0, 0.0, -0.2]),
            "spread": np.array([0.2, 1.0, 0.0]),
            "hammer": np.array([0.0, 0.0, 1.0]),
        }.get(activity)
        budget = self.lognormal(9.0, 0.6, 3.0, 24.0) / math.sqrt(s.tempo)  # task time [s]
        start = t
        angle = 0.0
        i = -1
        while i < 2 or t < start + budget:
            i += 1
            if axis is None:
                d = rng.normal(0.0, 1.0, 3)
                d[2] *= 0.4
            else:
                d = axis * (1.0 if i % 2 == 0 else -1.0) + rng.normal(0.0, 0.1, 3)
            vi = float(np.clip(v * rng.uniform(0.8, 1.25), v_lo, self.c.work_speed_m_s[1]))
            # fast strokes are long enough (>= ~0.22 s) to reach their speed
            a = max(float(rng.uniform(*amp)), min(0.12, vi * 0.22 / PEAK_RATIO))
            target = spot + a * d / np.linalg.norm(d) if i % 2 == 0 or axis is None else spot
            dist = float(np.linalg.norm(target - self.pos[worker]))
            T = self.duration(max(dist, 0.005), vi, 0.12)
            if activity == "screw":
                angle += (1.0 if i % 2 == 0 else -1.0) * float(rng.uniform(0.6, 1.3))
                angle = float(np.clip(angle, -1.4, 1.4))
                self.rotate(worker, t, rot0[worker] + np.array([0.0, 0.0, ws * angle]))
            end = self.move(worker, target, T, t)
            if rng.random() < 0.35:  # pause between strokes (a lid turned in steps)
                t = end + self.tempo_s(self.lognormal(0.25, 0.5, 0.05, 1.2))
            else:  # fluent: the next stroke starts before this one has fully stopped
                t = end - T * float(rng.uniform(0.0, 0.15))
        stop = self.busy[worker]
        self.hold(holder, start - self.tempo_s(0.05), stop + self.tempo_s(0.1))
        self.label(start, stop, HAND_FIXED[holder])
        if activity == "screw":
            self.rotate(worker, stop + 0.05, rot0[worker])
        # release and withdraw (null)
        self.t = stop + self.tempo_s(self.lognormal(0.3, 0.4, 0.1, 0.8))
        self.moderate(worker, self.rest[worker] + rng.normal(0.0, 0.02, 3))
        if rng.random() < 0.6:
            self.moderate(holder, self.rest[holder] + rng.normal(0.0, 0.02, 3),
                          self.t + self.tempo_s(float(rng.uniform(0.1, 0.5))))  # fmt: skip

    def task_seek(self, seeker: Side) -> None:
        """Reach for a cup / tool / switch: 1-3 fast reaches while the other hand is still."""
        rng, s = self.rng, self.s
        other = seeker.other
        self.last = "seek"
        if float(np.linalg.norm(self.pos[seeker] - self.rest[seeker])) > 0.08:
            self.settle(0.1)
            self.moderate(seeker, self.rest[seeker].copy())
        self.settle(0.3)
        t_start = self.t
        reaches = 1 + int(rng.random() < 0.4)
        fetched = False
        for i in range(reaches):
            start = self.pos[seeker].copy()
            u = np.array([rng.uniform(0.2, 1.0), _sign(seeker) * rng.uniform(0.0, 1.0),
                          rng.uniform(-0.25, 0.35)])  # fmt: skip
            dist = float(rng.uniform(*self.c.seek_distance_m)) * s.body_scale
            target = self.clip_reach(seeker, start + dist * u / np.linalg.norm(u))
            dist = float(np.linalg.norm(target - start))
            v = s.seek_peak_speed_m_s * float(rng.uniform(0.85, 1.15)) * s.tempo**0.25
            T = self.duration(dist, v, 0.25)
            end = self.move(seeker, target, T, self.t)
            self.label(self.t, end, HAND_SEEKING[seeker])
            self.t = end + self.tempo_s(self.lognormal(0.35, 0.45, 0.15, 1.2))  # grasp dwell
            last = i == reaches - 1
            if last and rng.random() < self.c.fetch_and_use_share:
                fetched = True
                back = self.work + np.array([0.0, _sign(seeker) * 0.12, 0.05]) * s.body_scale
                self.t = self.moderate(seeker, back)
            else:
                back = self.rest[seeker] + rng.normal(0.0, 0.02, 3)
                if rng.random() < 0.3:  # put it down elsewhere at moderate speed
                    back = back + np.array([0.08, 0.0, -0.04]) * s.body_scale
                self.t = self.moderate(seeker, back)
            self.t += self.tempo_s(float(rng.uniform(0.15, 0.35)))
        self.hold(other, t_start - self.tempo_s(0.1), self.t, stiff=True)
        if fetched:
            self.pending = ("work", seeker)

    def task_handover(self, giver: Side) -> None:
        """Pass a tool between the hands: together fast, ease up, meet, apart, stop."""
        rng, s = self.rng, self.s
        self.last = "handover"
        self.settle(0.15)
        L, R = Side.LEFT, Side.RIGHT
        if float(np.linalg.norm(self.pos[L] - self.pos[R])) < 0.28:
            for side in SIDES:
                self.moderate(side, self.rest[side] + np.array([0.0, _sign(side) * 0.04, 0.0]))
            self.settle(0.3)
        meet = 0.5 * (self.pos[L] + self.pos[R])
        meet += np.array([rng.uniform(0.0, 0.1), rng.uniform(-0.04, 0.04), rng.uniform(0.0, 0.1)])
        gap = float(rng.uniform(0.03, 0.08))
        pre = float(rng.uniform(0.03, 0.08))
        ey = np.array([0.0, 1.0, 0.0])
        t0 = self.t
        ends = []
        for side in SIDES:
            contact = meet + _sign(side) * (gap / 2) * ey
            before = contact + _sign(side) * pre * ey
            lag = 0.0 if side == giver else float(rng.uniform(0.0, 0.06))
            v = (
                s.handover_speed_m_s
                * float(rng.uniform(0.85, 1.15))
                * (1.0 if side == giver else 0.8)
            )
            d = float(np.linalg.norm(before - self.pos[side]))
            T = self.duration(d, v, 0.25)
            self.move(side, before, T, t0 + lag)
            ease = t0 + lag + T * float(rng.uniform(0.75, 0.9))  # retarget mid-movement
            ends.append(
                self.move(
                    side, contact, self.tempo_s(float(rng.uniform(0.3, 0.55))) + 0.2 * T, ease
                )
            )
        t = max(ends) + self.tempo_s(self.lognormal(0.3, 0.35, 0.15, 0.8))  # contact
        apart = float(rng.uniform(0.25, 0.5)) * s.body_scale
        ends = []
        for side in SIDES:
            target = meet + _sign(side) * (apart / 2) * ey + rng.normal(0.0, 0.02, 3)
            target[0] -= float(rng.uniform(0.0, 0.06))
            d = float(np.linalg.norm(target - self.pos[side]))
            v = float(rng.uniform(0.2, 0.4))
            ends.append(
                self.move(side, target, self.duration(d, v, 0.35), t + float(rng.uniform(0, 0.05)))
            )
        self.label(t0, max(ends), SELF_HANDOVER)
        self.t = max(ends)

    def task_carry(self, lead: Side) -> None:
        """Carry a tray / lift a pot / turn a box: joint rigid motion in task space."""
        rng, s = self.rng, self.s
        self.last = "carry"
        self.settle(0.15)
        L, R = Side.LEFT, Side.RIGHT
        width = float(np.clip(rng.uniform(*self.c.carry_width_m) * s.body_scale, 0.12, 0.58))
        obj = self.work + np.array(
            [rng.uniform(0.0, 0.1), rng.uniform(-0.08, 0.08), rng.uniform(-0.08, 0.0)]
        )
        ey = np.array([0.0, 1.0, 0.0])
        ends = []
        for side in (lead, lead.other):
            lag = 0.0 if side == lead else float(rng.uniform(0.0, 0.3))
            ends.append(self.moderate(side, obj + _sign(side) * (width / 2) * ey, self.t + lag))
        t = max(ends) + self.tempo_s(self.lognormal(0.4, 0.35, 0.2, 1.0))  # grip
        kind = ("tray", "pot", "box")[int(rng.integers(3))]
        legs = 2 + int(rng.integers(3))
        c = obj.copy()
        d = self.pos[R] - self.pos[L]
        dt = 1.0 / self.c.internal_rate_hz
        start = t
        cmds = self.plan.task_commands
        cmds.append(_Command(t, 0, c.copy(), 0, "posture"))
        cmds.append(_Command(t, 1, d.copy(), 0, "stiff"))
        theta = 0.0
        for i in range(legs):
            if kind == "pot" and i == 0:
                delta = np.array([0.0, 0.0, rng.uniform(0.08, 0.22)])
            else:
                delta = rng.normal(0.0, 1.0, 3) * np.array([1.0, 1.0, 0.3])
                delta *= float(rng.uniform(0.08, 0.35)) / np.linalg.norm(delta)
            target = c + delta
            target[0] = float(np.clip(target[0], 0.2 * s.body_scale, 0.6 * s.body_scale))
            target[1] = float(np.clip(target[1], -0.3 * s.body_scale, 0.3 * s.body_scale))
            dist = float(np.linalg.norm(target - c))
            v = s.carry_speed_m_s * float(rng.uniform(0.85, 1.15)) * s.tempo**0.25
            T = self.duration(max(dist, 0.05), min(v, 0.6), 0.4)
            steps = max(1, int(round(T / dt)))
            cmds.append(_Command(t, 0, target.copy(), steps, "move"))
            if kind == "box":  # the relative vector turns with the box (shared rotation)
                dtheta = float(rng.uniform(0.15, 0.5)) * (1.0 if rng.random() < 0.5 else -1.0)
                frac = _smooth(np.arange(1, steps + 1) / steps)
                track = np.array([_rotz(theta + dtheta * f) @ d for f in frac])
                cmds.append(_Command(t, 1, track, 0, "stiff"))
                theta += dtheta
                for side in SIDES:
                    r = Rotation.from_rotvec([0.0, 0.0, dtheta]) * Rotation.from_rotvec(
                        self.rv[side]
                    )
                    self.rotate(side, t, r.as_rotvec())
            c = target
            t = t + steps * dt
            if i < legs - 1:
                t += float(rng.uniform(0.1, 0.45))  # short pause, still gripping
        stop = t
        self.plan.coupled.append((start, stop))
        self.label(start, stop, FIXED_OFFSET)
        dfin = _rotz(theta) @ d
        self.pos[L], self.pos[R] = c - dfin / 2, c + dfin / 2
        for side in SIDES:
            self.plan.commands.append(
                _Command(stop, int(side), self.pos[side].copy(), 0, "posture")
            )
            self.busy[side] = stop
        self.t = stop + self.tempo_s(self.lognormal(0.3, 0.35, 0.15, 0.8))  # release
        for side in SIDES:
            out = self.pos[side] + _sign(side) * float(rng.uniform(0.05, 0.12)) * ey
            out[0] -= float(rng.uniform(0.02, 0.08))
            self.moderate(side, out, self.t + float(rng.uniform(0.0, 0.2)))
        for side in SIDES:
            self.rotate(side, self.t + 0.3, np.zeros(3))


def _sign(side: Side) -> float:
    """+1 for the left hand (y points left), −1 for the right."""
    return 1.0 if side == Side.LEFT else -1.0


def _smooth(x: np.ndarray) -> np.ndarray:
    """A smooth 0→1 ramp (cosine) for the box's turning reference."""
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(x, 0.0, 1.0))


def _rotz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------------------
# Simulation


def _fill(commands: list[_Command], n: int, dt: float, plant: _Plant) -> tuple[np.ndarray, ...]:
    """Per-step gain rows (n, 3, 2) and position targets (n, 2, 3) of the two channels."""
    gain = np.zeros((n, 3, 2))
    target = np.zeros((n, 2, 3))
    hold = {"posture": plant.posture, "stiff": plant.stiff, "move": plant.posture}
    for group in (0, 1):
        cmds = sorted((c for c in commands if c.group == group), key=lambda c: c.t0)
        starts = [min(n, int(round(c.t0 / dt))) for c in cmds]
        for i, cmd in enumerate(cmds):
            k0 = starts[i]
            k1 = starts[i + 1] if i + 1 < len(cmds) else n
            if k1 <= k0:
                continue
            if cmd.target.ndim == 2:  # a tracked reference, then its last sample
                m = min(cmd.target.shape[0], k1 - k0)
                target[k0 : k0 + m, group] = cmd.target[:m]
                target[k0 + m : k1, group] = cmd.target[-1]
            else:
                target[k0:k1, group] = cmd.target
            gain[k0:k1, :, group] = hold[cmd.gain]
            if cmd.steps > 0:
                m = min(cmd.steps, k1 - k0)
                gain[k0 : k0 + m, :, group] = plant.table[cmd.steps - np.arange(m)]
    return gain, target


def _intervals_mask(spans: list[tuple[float, float]], n: int, dt: float) -> np.ndarray:
    mask = np.zeros(n, dtype=bool)
    for a, b in spans:
        mask[min(n, int(round(a / dt))) : min(n, int(round(b / dt)))] = True
    return mask


def _simulate_positions(
    plan: _Plan, style: FeedbackStyle, plant: _Plant, n: int, dt: float, seqs: list
) -> tuple[np.ndarray, np.ndarray]:
    """Run the delayed-feedback LQG loop on n steps; return positions (n+1, 2, 3) and the
    carry mask (n,)."""
    gh, th = _fill(plan.commands, n, dt, plant)
    gt, tt = _fill(plan.task_commands, n, dt, plant)
    coupled = _intervals_mask(plan.coupled, n, dt)
    gain = np.where(coupled[:, None, None], gt, gh)  # (n, 3, 2)
    gain = np.repeat(gain, 3, axis=2)  # (n, 3, 6): columns hand*3 + axis
    goal = np.zeros((n, 3, 6))
    goal[:, 0, :] = np.where(coupled[:, None, None], tt, th).reshape(n, 6)
    A, B, K = plant.A, plant.B, plant.kalman
    d = max(1, int(round(style.sensory_delay_s / dt)))
    AdK = np.linalg.matrix_power(A, d) @ K
    Bc = B[:, None]
    # u = -Σ_rows G∘(x̂ − x*) = ug − Σ_rows G∘x̂ in hand mode (ug precomputed)
    ug = (gain * goal).sum(axis=1)
    noisy = not style.still
    if noisy:  # |u|·ε has the law of u·ε for symmetric ε: u·(1 + σ_m ε₁) + σ_a ε₂
        gain_m = 1.0 + np.random.default_rng(seqs[0]).standard_normal((n, 6)) * (
            style.motor_noise_sdn
        )
        add = np.random.default_rng(seqs[1]).standard_normal((n, 6))
        add *= style.motor_noise_additive_m_s2
        meas_noise = np.random.default_rng(seqs[2]).standard_normal((n + 1, 2, 6))
        meas_noise[:, 0] *= style.sensory_noise_pos_m
        meas_noise[:, 1] *= style.sensory_noise_vel_m_s
    else:
        gain_m, add, meas_noise = np.ones((n, 6)), np.zeros((n, 6)), np.zeros((n + 1, 2, 6))
    # W = [X | z | x̂] (3, 18): true state, Kalman estimate of the delayed state x_{k−d},
    # and the current estimate x̂_k = A^d z_{k−d} + Σ A^i B u_{k−1−i}; one A @ W per step.
    W = np.zeros((3, 18))
    W[0, :6] = W[0, 6:12] = W[0, 12:] = th[0].reshape(6)
    hist = np.empty((n + 1, 2, 6))  # true position and velocity (output)
    meas = np.empty((n + 1, 2, 6))  # what the senses report about each step
    hist[0] = W[:2, :6]
    meas[0] = hist[0] + meas_noise[0]
    uh = np.zeros((n + d, 6))  # command history, uh[k + d] = u_k
    drive = np.zeros(18)  # [applied command | u_{k−d} | u_k]
    KK = np.vstack([K, AdK])  # (6, 2): corrections of z and of x̂
    to_task, from_task = _TO_TASK, _FROM_TASK
    add_reduce = np.add.reduce
    d_shift = np.zeros(3)  # relative position at the grasp minus the planned one [m]
    for k in range(n):
        xh = W[:, 12:]
        if coupled[k]:
            task = xh @ to_task - goal[k]
            if not coupled[k - 1] or k == 0:  # grasp: hold the relative pose as gripped
                d_shift = task[0, 3:].copy()
            task[0, 3:] -= d_shift
            u = -(add_reduce(gain[k] * task, 0) @ from_task)
        else:
            u = ug[k] - add_reduce(gain[k] * xh, 0)
        drive[:6] = u * gain_m[k] + add[k]
        drive[6:12] = uh[k]
        drive[12:] = u
        uh[k + d] = u
        W = A @ W + Bc * drive
        hist[k + 1] = W[:2, :6]
        np.add(W[:2, :6], meas_noise[k + 1], out=meas[k + 1])
        corr = KK @ (meas[max(k + 1 - d, 0)] - W[:2, 6:12])
        W[:, 6:12] += corr[:3]
        W[:, 12:] += corr[3:]
    pos = hist[:, 0, :].reshape(n + 1, 2, 3)
    return pos, coupled


def _rotation_track(plan: _Plan, style: FeedbackStyle, n: int, dt: float, seq) -> np.ndarray:
    """Rotation vectors (n+1, 2, 3) under r̈ = ω²(r* − r) − 2ζω ṙ plus signal-dependent
    noise (∝ the nominal rotation speed) fed through the same loop."""
    ref = np.zeros((n + 1, 2, 3))
    for side in (0, 1):
        items = sorted((r for r in plan.rot if r[0] == side), key=lambda r: r[1])
        for i, (_, t0, rv) in enumerate(items):
            k0 = min(n + 1, int(round(t0 / dt)))
            k1 = min(n + 1, int(round(items[i + 1][1] / dt))) if i + 1 < len(items) else n + 1
            ref[k0:k1, side] = rv
    w = 2.0 * math.pi * style.rotation_natural_hz * math.sqrt(style.tempo)
    z = style.rotation_damping
    # exact (zero-order-hold) discretisation of the second-order loop as an IIR filter
    ac = np.array([[0.0, 1.0], [-(w**2), -2.0 * z * w]])
    e = scipy.linalg.expm(np.block([[ac * dt, np.array([[0.0], [w**2 * dt]])], [np.zeros((1, 3))]]))
    Ad, Bd = e[:2, :2], e[:2, 2]
    a = np.array([1.0, -np.trace(Ad), np.linalg.det(Ad)])
    b = np.array([0.0, Bd[0], Ad[0, 1] * Bd[1] - Ad[1, 1] * Bd[0]])
    flat = (ref - ref[:1]).reshape(n + 1, 6)
    r = lfilter(b, a, flat, axis=0)
    if not style.still:
        speed = np.abs(np.gradient(r, dt, axis=0))
        eps = np.random.default_rng(seq).standard_normal(r.shape)
        r = r + lfilter(b, a, style.motor_noise_sdn * 0.1 * speed * eps, axis=0)
    return r.reshape(n + 1, 2, 3) + ref[:1]


def _resonator(x: np.ndarray, f_hz: float, bw_hz: float, dt: float) -> np.ndarray:
    """Band-pass Gaussian noise: white x through poles ρ·e^{±iθ}, scaled to unit RMS."""
    theta = 2.0 * math.pi * f_hz * dt
    rho = math.exp(-math.pi * bw_hz * dt)
    a1, a2 = -2.0 * rho * math.cos(theta), rho**2
    var = (1.0 + a2) / ((1.0 - a2) * ((1.0 + a2) ** 2 - a1**2))  # AR(2) output variance
    return lfilter([1.0], [1.0, a1, a2], x, axis=0) / math.sqrt(var)


def _output_noise(style: FeedbackStyle, n: int, dt: float, seqs: list) -> tuple[np.ndarray, ...]:
    """Tremor (n+1, 2, 3), orientation tremor (n+1, 2, 3) and drift (n+1, 2, 3)."""
    zeros = np.zeros((n + 1, 2, 3))
    if style.still:
        return zeros, zeros.copy(), zeros.copy()
    g1, g2, g3 = (np.random.default_rng(s) for s in seqs)
    warm = int(round(2.0 / dt))
    main = _resonator(g1.standard_normal((warm + n + 1, 12)), style.tremor_hz,
                      style.tremor_bandwidth_hz, dt)[warm:]  # fmt: skip
    low = _resonator(g2.standard_normal((warm + n + 1, 12)), style.low_tremor_hz,
                     style.tremor_bandwidth_hz, dt)[warm:]  # fmt: skip
    f = style.low_tremor_fraction
    tremor = (math.sqrt(1.0 - f**2) * main + f * low) * (style.tremor_rms_m / math.sqrt(3.0))
    tremor = tremor.reshape(n + 1, 2, 6)
    phi = math.exp(-2.0 * math.pi * style.drift_corner_hz * dt)
    e = g3.standard_normal((n + 1, 6))
    e[1:] *= math.sqrt(1.0 - phi**2)
    drift = lfilter([1.0], [1.0, -phi], e, axis=0) * (style.drift_rms_m / math.sqrt(3.0))
    ang = tremor[..., 3:] / style.tremor_lever_m
    return tremor[..., :3].copy(), ang, drift.reshape(n + 1, 2, 3)


_REFERENCE = (  # neutral hand orientations: palms facing each other
    Rotation.from_euler("x", 90.0, degrees=True),
    Rotation.from_euler("x", -90.0, degrees=True),
)
_PRECEDENCE = (  # low to high: later labels overwrite earlier ones
    HAND_SEEKING[Side.LEFT],
    HAND_SEEKING[Side.RIGHT],
    HAND_FIXED[Side.LEFT],
    HAND_FIXED[Side.RIGHT],
    FIXED_OFFSET,
    SELF_HANDOVER,
)


class FeedbackOperator:
    """A family-C simulated operator: deterministic given (style, seed, config)."""

    def __init__(
        self, style: FeedbackStyle, seed: int, config: FeedbackConfig | None = None
    ) -> None:
        self.style = style
        self.config = config if config is not None else FeedbackConfig()
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
        children = np.random.SeedSequence(int(seed)).spawn(10)
        plan_seq, self._rot_seq, self._sample_seq, self._tracker_seq = children[:4]
        self._motor_seqs = children[4:7]  # multiplicative, additive motor; sensory noise
        self._noise_seqs = children[7:10]  # tremor, low tremor, drift
        self._dt = 1.0 / self.config.internal_rate_hz
        self._planner = _Planner(style, self.config, np.random.default_rng(plan_seq))
        self._plant = _Plant.build(style, self._dt)
        self._grid: tuple[np.ndarray, np.ndarray] | None = None
        self._grid_end = -1.0

    @classmethod
    def from_seed(cls, seed: int, config: FeedbackConfig | None = None) -> FeedbackOperator:
        """Style from the first child of ``SeedSequence(seed)``, motion from the second."""
        config = config if config is not None else FeedbackConfig()
        style_seq, motion_seq = np.random.SeedSequence(int(seed)).spawn(2)
        style = draw_style(config, np.random.default_rng(style_seq))
        return cls(style, int(motion_seq.generate_state(1)[0]), config)

    @property
    def plan(self) -> _Plan:
        return self._planner.plan

    def episodes(self, until: float) -> list[tuple[float, float, str, int]]:
        """The task grammar's episodes up to ``until`` [s], without simulating any
        motion: (start [s], end [s], task kind, lead side index) each."""
        return list(self._planner.plan_until(float(until)).episodes)

    def _ensure(self, t_max: float) -> None:
        if self._grid is not None and t_max <= self._grid_end:
            return
        dt, style = self._dt, self.style
        end = max(t_max, 1.0) + SIM_MARGIN_S
        plan = self._planner.plan_until(end + MAX_MOVE_S)
        n = int(math.ceil(end / dt))
        pos, coupled = _simulate_positions(plan, style, self._plant, n, dt, self._motor_seqs)
        rot = _rotation_track(plan, style, n, dt, self._rot_seq)
        tremor, ang, drift = _output_noise(style, n, dt, self._noise_seqs)
        if not style.still:  # a rigid grip transmits the common part of the tremor
            w = np.convolve(np.r_[coupled, False].astype(float), np.ones(25) / 25, mode="same")
            keep = 1.0 - w * (1.0 - self.config.carry_tremor_coupling)
            common = tremor.mean(axis=1, keepdims=True)
            tremor = common + (tremor - common) * keep[:, None, None]
        pos = pos + tremor + drift
        rot = rot + ang
        if style.still:  # a resting hand on a noiseless tracker is exactly still
            for side, a, b in plan.still:
                k0, k1 = min(n, int(round(a / dt))), min(n + 1, int(round(b / dt)) + 1)
                pos[k0:k1, side] = pos[k0, side]
                rot[k0:k1, side] = rot[k0, side]
        self._grid = (pos, rot)
        self._grid_end = n * dt - 1e-9

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """Positions (n, 2, 3) [m], quaternions (n, 2, 4) xyzw and labels at times ``t``
        [s ≥ 0], linear interpolation of the internal grid: x = g_i + w·(g_{i+1} − g_i)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        if t.size and (not np.all(np.isfinite(t)) or t.min() < 0.0):
            raise ConfigError("sample times t must be finite and >= 0")
        self._ensure(float(t.max()) if t.size else 0.0)
        pos_g, rot_g = self._grid
        f = t / self._dt
        i = np.minimum(np.floor(f).astype(int), pos_g.shape[0] - 2)
        w = (f - i)[:, None, None]
        pos = pos_g[i] + w * (pos_g[i + 1] - pos_g[i])
        rot = rot_g[i] + w * (rot_g[i + 1] - rot_g[i])
        if not self.style.still and self.style.tracker_noise_m > 0.0:
            rng = np.random.default_rng(self._tracker_seq)
            pos = pos + rng.standard_normal(pos.shape) * self.style.tracker_noise_m
        quat = np.empty((t.size, 2, 4))
        for side in SIDES:
            q = (Rotation.from_rotvec(rot[:, side]) * _REFERENCE[side]).as_quat()
            quat[:, side] = _sign_continuous(q)
        return pos, quat, self.labels_at(t)

    def labels_at(self, t: np.ndarray) -> list[str]:
        """Label per time from the plan's labelled phases (null elsewhere)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        out = np.full(t.size, ACTION_LABELS.index(NULL_LABEL), dtype=int)
        spans = self._planner.plan.labels
        for label in _PRECEDENCE:
            code = ACTION_LABELS.index(label)
            for a, b, lab in spans:
                if lab == label:
                    out[np.searchsorted(t, a) : np.searchsorted(t, b)] = code
        return [ACTION_LABELS[c] for c in out]

    def generate(
        self,
        duration_s: float,
        rate_hz: float = 100.0,
        jitter: float = 0.0,
        drop_probability: float = 0.0,
    ) -> HandTrajectory:
        """A labelled recording of ``duration_s`` [s] at ``rate_hz`` [Hz].

        Sample i is taken at t_i = i/rate + ε_i, ε_i ~ N(0, (jitter/rate)²) clipped to
        ±0.49/rate (t stays strictly increasing); each sample is then dropped with
        ``drop_probability`` (the first always kept). The same call gives the same data.
        """
        rng = np.random.default_rng(self._sample_seq)
        t = sample_times(duration_s, rate_hz, jitter, drop_probability, rng)
        pos, quat, labels = self.sample(t)
        return HandTrajectory.from_arrays(t, pos, quat, labels)


def _sign_continuous(q: np.ndarray) -> np.ndarray:
    """Quaternion signs chosen so neighbours have a non-negative dot product (w₀ ≥ 0)."""
    if q.shape[0] == 0:
        return q
    q = q.copy()
    flip = np.ones(q.shape[0])
    flip[0] = -1.0 if q[0, 3] < 0.0 else 1.0
    flip[1:] = np.where(np.einsum("ij,ij->i", q[1:], q[:-1]) < 0.0, -1.0, 1.0)
    return q * np.cumprod(flip)[:, None]


# --------------------------------------------------------------------------------------
# Dataset writer


def generate_dataset_c(
    out_dir: str | os.PathLike[str],
    operators: int,
    minutes: float,
    seed: int,
    rate_hz: float = 100.0,
    jitter: float = 0.0,
    drop_probability: float = 0.0,
    config: FeedbackConfig | None = None,
) -> list[Path]:
    """Write ``operator_000.csv``, ... (one family-C operator each) and ``manifest.json``.

    Operator i's style is drawn from ``SeedSequence([seed, i])`` (first child), its motion
    seed from the second child. Returns the CSV paths in operator order.
    """
    config = config if config is not None else FeedbackConfig()
    return write_family_dataset(
        out_dir, operators, minutes, seed, rate_hz, jitter, drop_probability,
        family=FAMILY, generator=GENERATOR, config=config, draw_style=draw_style,
        make_operator=FeedbackOperator,
    )  # fmt: skip
