"""Kinematic features of the two hands (SPEC section 3, paper eqs. 1 and 7) and the
bilateral filter for recorded data (SPEC eqs. 3–6).

Per sample t, with dominant hand d and non-dominant hand n (right-dominant by default),
positions p, unit quaternions q and Δt the time since the previous (valid) sample:

    Φ_t = [ ‖p_d − p_n‖,                                   hand distance       [m]
            (‖p_d − p_n‖ − ‖p_d,t−1 − p_n,t−1‖) / Δt,       its rate            [m/s]
            ‖p_d,t − p_d,t−1‖ / Δt,                         dominant speed      [m/s]
            ‖log(q_d,t−1⁻¹ q_d,t)‖ / Δt,                    dominant ang. speed [rad/s]
            ‖p_n,t − p_n,t−1‖ / Δt,                         other speed         [m/s]
            ‖log(q_n,t−1⁻¹ q_n,t)‖ / Δt ]                   other ang. speed    [rad/s]

Dividing by Δt (the SPEC's deviation from the paper) makes the features rates, so one
model serves any input rate and jittery timestamps. The first sample has no predecessor:
its four rates are 0. A sample with an invalid hand (NaN, zero quaternion, stale) yields
the previous row again and is skipped as a predecessor: the next valid sample's rates
use the time since the last valid one. :class:`FeatureStream` (one sample in, one row
out, for the control loop) and :func:`compute_features` (a whole recording) give the
same rows (tested).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from qp_bimanual.errors import ConfigError
from qp_bimanual.geometry import quat_angle_between, quat_conjugate, quat_exp, quat_log
from qp_bimanual.geometry import quat_multiply as _qmul
from qp_bimanual.hands import WORKSPACE_BOUND, HandFrame, Side
from qp_bimanual.jit import kernel

FEATURE_NAMES: tuple[str, ...] = (
    "hand_distance",
    "hand_distance_rate",
    "dominant_speed",
    "dominant_angular_speed",
    "nondominant_speed",
    "nondominant_angular_speed",
)
FEATURE_UNITS: tuple[str, ...] = ("m", "m/s", "m/s", "rad/s", "m/s", "rad/s")
N_FEATURES = len(FEATURE_NAMES)


FEATURE_SETS: tuple[str, ...] = ("paper", "invariant")
CLOCKS: tuple[str, ...] = ("wall", "operator")

INVARIANT_FEATURE_NAMES: tuple[str, ...] = (
    "log_distance_long",
    "log_distance_short",
    "closing_share",
    "log_speed_dominant",
    "log_speed_nondominant",
    "log_slow_speed_dominant",
    "log_slow_speed_nondominant",
    "speed_share",
    "velocity_incoherence",
    "log_angular_speed_dominant",
    "log_angular_speed_nondominant",
    "angular_incoherence",
    "forward_share_dominant",
    "forward_share_nondominant",
)


@dataclass(frozen=True)
class FeatureConfig:
    """Which features the classifier sees, and the operator's handedness.

    Attributes:
        dominant: ``"right"`` (default) or ``"left"``: the hand called d below.
        feature_set: ``"paper"``, the six SPEC section 3 rows (:class:`FeatureStream`), or
            ``"invariant"``, the dimensionless rows of :class:`InvariantFeatureStream`.
        filter_time: τ_f of the fast velocity low-pass (two cascaded first-order
            stages) [s]; physiological tremor (8–12 Hz) is attenuated ≈ 5× by it.
        slow_filter_time: τ_s of the slow velocity low-pass [s] (tremor ≈ 60×).
        distance_time: τ of the short running mean of the hand distance [s].
        scale_time: τ of the running operator scales (hand distance, speed, angular
            speed) [s].
        prior_time: weight of the prior scales, as seconds of data [s].
        prior_speed: prior speed scale S_v [m/s].
        prior_angular_speed: prior angular-speed scale S_ω [rad/s].
        floor: κ, the floor of every speed ratio, as a fraction of its scale (keeps the
            logarithm of a still hand finite and scale-free).
        clock: what the model clock counts (:class:`ClockedFeatureStream`): ``"wall"``
            seconds, or ``"operator"`` time, wall time × the operator's tempo ρ
            (:class:`TempoEstimate`), so that a person moving at half speed is seen at
            the tempo of the training people (invariant set only).
        tempo_reference: r₀, the tempo rate S / D [1/s] at which ρ = 1.
        tempo_range: ρ is kept within [1 / range, range] [-] (≥ 1).
    """

    dominant: str = "right"
    feature_set: str = "paper"
    filter_time: float = 0.03  # [s]
    slow_filter_time: float = 0.12  # [s]
    distance_time: float = 2.0  # [s]
    scale_time: float = 20.0  # [s]
    prior_time: float = 1.0  # [s]
    prior_speed: float = 0.2  # [m/s]
    prior_angular_speed: float = 0.6  # [rad/s]
    floor: float = 0.05  # [-]
    clock: str = "wall"
    tempo_reference: float = 0.28  # [1/s]
    tempo_range: float = 4.0  # [-]

    def __post_init__(self) -> None:
        if self.dominant not in ("left", "right"):
            raise ConfigError(
                f"FeatureConfig.dominant must be 'left' or 'right', got {self.dominant!r}"
            )
        if self.feature_set not in FEATURE_SETS:
            raise ConfigError(
                f"FeatureConfig.feature_set must be one of {FEATURE_SETS}, got {self.feature_set!r}"
            )
        if self.clock not in CLOCKS:
            raise ConfigError(f"FeatureConfig.clock must be one of {CLOCKS}, got {self.clock!r}")
        if self.clock == "operator" and self.feature_set != "invariant":
            raise ConfigError("FeatureConfig.clock 'operator' needs the 'invariant' feature set")
        for f in fields(self)[2:]:
            if f.name == "clock":
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"FeatureConfig.{f.name} must be a number, got {value!r}")
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"FeatureConfig.{f.name} must be > 0, got {value!r}")
        if self.tempo_range < 1.0:
            raise ConfigError(f"FeatureConfig.tempo_range must be >= 1, got {self.tempo_range!r}")

    @property
    def dominant_side(self) -> Side:
        return Side.RIGHT if self.dominant == "right" else Side.LEFT

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the feature columns, in order."""
        return FEATURE_NAMES if self.feature_set == "paper" else INVARIANT_FEATURE_NAMES

    @property
    def n_features(self) -> int:
        return len(self.names)

    def to_dict(self) -> dict[str, object]:
        if self.feature_set == "paper":  # the only fields the paper set uses
            return {"dominant": self.dominant, "feature_set": "paper"}
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> FeatureConfig:
        """Inverse of :meth:`to_dict`; ``{"dominant": ...}`` alone (model files before
        the invariant set) is the paper set."""
        if not isinstance(data, dict):
            raise ConfigError(f"FeatureConfig: expected a mapping, got {data!r}")
        unknown = set(data) - {f.name for f in fields(cls)}
        if unknown:
            raise ConfigError(f"FeatureConfig: unknown fields {sorted(unknown)}")
        return cls(**data)

    def stream(self) -> FeatureStream | InvariantFeatureStream:
        """A fresh per-sample stream of this feature set."""
        if self.feature_set == "paper":
            return FeatureStream(self)
        return InvariantFeatureStream(self)


def compute_features(
    t: np.ndarray,
    position: np.ndarray,
    quaternion: np.ndarray,
    config: FeatureConfig | None = None,
    valid: np.ndarray | None = None,
) -> np.ndarray:
    """(N, 6) feature rows of a recording: ``t`` (N,) [s] strictly increasing,
    ``position`` (N, 2, 3) [m], ``quaternion`` (N, 2, 4) unit (x, y, z, w), ``valid``
    (N, 2) (default: all valid). Rows of invalid samples repeat the previous row (zeros
    before the first valid sample)."""
    config = config or FeatureConfig()
    t = np.asarray(t, dtype=float)
    n = len(t)
    ok = _valid_samples("compute_features", n, position, quaternion, valid)
    idx = np.flatnonzero(ok)
    out = np.zeros((n, N_FEATURES))
    if len(idx) == 0:
        return out
    if np.any(np.diff(t[idx]) <= 0.0):
        raise ValueError("compute_features: sample times must be strictly increasing")
    d, o = config.dominant_side, config.dominant_side.other
    p, q, tv = position[idx], quaternion[idx], t[idx]
    rows = np.zeros((len(idx), N_FEATURES))
    distance = np.linalg.norm(p[:, d] - p[:, o], axis=1)
    rows[:, 0] = distance
    dt = np.diff(tv)
    rows[1:, 1] = np.diff(distance) / dt
    for column, side in ((2, d), (4, o)):
        rows[1:, column] = np.linalg.norm(np.diff(p[:, side], axis=0), axis=1) / dt
        rows[1:, column + 1] = quat_angle_between(q[:-1, side], q[1:, side]) / dt
    # forward-fill over invalid samples: row i is the last valid row at or before i
    last_valid = np.maximum.accumulate(np.where(ok, np.arange(n), -1))
    has = last_valid >= 0
    position_in_rows = np.cumsum(ok) - 1  # index into ``rows`` of the last valid sample
    out[has] = rows[position_in_rows[has]]
    return out


def _valid_samples(
    caller: str,
    n: int,
    position: np.ndarray,
    quaternion: np.ndarray,
    valid: np.ndarray | None,
) -> np.ndarray:
    """(N,) True where both hands are valid, after checking the array shapes."""
    if position.shape != (n, 2, 3) or quaternion.shape != (n, 2, 4):
        raise ValueError(
            f"{caller}: need position (N, 2, 3) and quaternion (N, 2, 4) for N = {n}, "
            f"got {position.shape} and {quaternion.shape}"
        )
    return np.ones(n, dtype=bool) if valid is None else np.asarray(valid, dtype=bool).all(axis=1)


class _SampleStream:
    """One valid sample in, one feature row out (:meth:`update_arrays`, per subclass);
    an invalid sample returns the previous row again."""

    _row: np.ndarray

    @property
    def row(self) -> np.ndarray:
        """The last row returned (zeros before the first valid sample)."""
        return self._row

    def update(self, frame: HandFrame) -> np.ndarray:
        """The row at ``frame`` (a copy; see the class docstring)."""
        if not frame.all_valid:
            return self._row.copy()
        return self.update_arrays(frame.t, frame.position, frame.quaternion)

    def update_arrays(self, t: float, position: np.ndarray, quaternion: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class FeatureStream(_SampleStream):
    """Streaming features: :meth:`update` takes one sample and returns its row (6,).

    Same definitions and invalid-sample rule as :func:`compute_features`; a sample
    whose time does not advance past the last valid one is treated as invalid.
    """

    def __init__(self, config: FeatureConfig | None = None) -> None:
        self.config = config or FeatureConfig()
        self._d = int(self.config.dominant_side)
        self._o = 1 - self._d
        self.reset()

    def reset(self) -> None:
        self._prev: tuple[float, list, list, float] | None = None  # t, p, q, distance
        self._row = np.zeros(N_FEATURES)

    def update_arrays(self, t: float, position: np.ndarray, quaternion: np.ndarray) -> np.ndarray:
        """As :meth:`update`, from a valid sample's time [s], (2, 3) positions [m] and
        (2, 4) unit quaternions."""
        p = position.tolist()
        q = quaternion.tolist()
        d, o = self._d, self._o
        distance = math.dist(p[d], p[o])
        prev = self._prev
        if prev is None:
            row = [distance, 0.0, 0.0, 0.0, 0.0, 0.0]
        else:
            t0, p0, q0, distance0 = prev
            dt = t - t0
            if not dt > 0.0:
                return self._row.copy()
            row = [
                distance,
                (distance - distance0) / dt,
                math.dist(p[d], p0[d]) / dt,
                _angle(q0[d], q[d]) / dt,
                math.dist(p[o], p0[o]) / dt,
                _angle(q0[o], q[o]) / dt,
            ]
        self._prev = (t, p, q, distance)
        self._row = np.array(row)
        return self._row.copy()


class InvariantFeatureStream(_SampleStream):
    """Dimensionless features of the two hands, invariant by construction to the
    operator's scale and robust to tremor (the ``"invariant"`` feature set).

    Why: a model on the six raw SPEC rows learns the hand separations and speeds of its
    training people (0.17–0.27 m of work distance, 0.3–0.8 m/s of work speed) and fails on
    a person who works 0.4 m apart at 0.1 m/s, and raw per-sample speeds of a still hand
    are dominated by tremor (1 mm RMS at 10 Hz reads as ≈ 0.09 m/s). So, per sample at
    time t (Δt since the previous one; d the dominant, n the other hand):

    * velocities v = Δp / Δt and world angular velocities ω = log(q_t q_{t−1}⁻¹) / Δt,
      low-passed by two cascaded first-order stages (τ_f: u, w; τ_s: U);
    * running operator scales, estimated online: the hand distance D_long (τ =
      ``scale_time``) and D_short (τ = ``distance_time``), the speed scale S_v = running
      mean of max(‖u_d‖, ‖u_n‖) and S_ω likewise. A running mean starts as the mean of
      all data so far plus ``prior_time`` seconds of the prior, then forgets with its τ:
      x̄ ← x̄ + Δt / min(τ, prior_time + elapsed) · (x − x̄);
    * rows (κ = ``floor``):

      ==========================  ==========================================  ============
      log_distance_long           log(‖p_d − p_n‖ / D_long)                   separation
      log_distance_short          log(‖p_d − p_n‖ / D_short)                  its change
      closing_share               ê · (u_d − u_n) / (‖u_d‖ + ‖u_n‖ + κ S_v)  ∈ (−1, 1)
      log_speed_{d,n}             log(‖u‖ / S_v + κ)
      log_slow_speed_{d,n}        log(‖U‖ / S_v + κ)
      speed_share                 (‖U_d‖ − ‖U_n‖) / (‖U_d‖ + ‖U_n‖ + κ S_v)  ∈ (−1, 1)
      velocity_incoherence        ‖u_d − u_n‖ / (‖u_d‖ + ‖u_n‖ + κ S_v)      0: rigid
      log_angular_speed_{d,n}     log(‖w‖ / S_ω + κ)
      angular_incoherence         ‖w_d − w_n‖ / (‖w_d‖ + ‖w_n‖ + κ S_ω)
      forward_share_{d,n}         U · x̂ / (‖U‖ + κ S_v)                       ∈ (−1, 1)
      ==========================  ==========================================  ============

      with ê = (p_d − p_n) / ‖p_d − p_n‖ (closing_share > 0: the hands separate) and x̂
      the tracking frame's forward axis (SPEC §9): a reach *out* for an object moves
      forward, bringing it back moves toward the body, and both move one hand only.

    Scaling every position by k scales distances, speeds and their running scales alike,
    so after the priors are forgotten every row is unchanged; a change of tempo changes
    only the filters' view of the motion, which the training augmentation covers. The
    paper's six rows stay available as the ``"paper"`` set. Invalid samples and samples
    whose time does not advance return the previous row.
    """

    def __init__(self, config: FeatureConfig | None = None) -> None:
        self.config = c = config or FeatureConfig(feature_set="invariant")
        self._d = int(self.config.dominant_side)
        self._settings = np.array(
            [c.filter_time, c.slow_filter_time, c.scale_time, c.prior_time, c.distance_time]
            + [c.floor]
        )
        self.reset()

    def reset(self) -> None:
        c = self.config
        self._row = np.zeros(len(INVARIANT_FEATURE_NAMES))
        # started (0/1), t of the last sample, t of the first, D_long, D_short, S_v, S_ω
        self._state = np.array([0.0, 0.0, 0.0, 0.0, 0.0, c.prior_speed, c.prior_angular_speed])
        self._p_prev, self._q_prev = np.zeros((2, 3)), np.zeros((2, 4))  # the last sample
        # per hand: fast stage 1, fast (u), slow stage 1, slow (U), angular 1, angular (w)
        self._filters = np.zeros((2, 6, 3))

    def update_arrays(self, t: float, position: np.ndarray, quaternion: np.ndarray) -> np.ndarray:
        """As :meth:`update`, from a valid sample's time [s], (2, 3) positions [m] and
        (2, 4) unit quaternions."""
        _invariant_step(
            float(t),
            np.asarray(position, dtype=float),
            np.asarray(quaternion, dtype=float),
            self._d,
            self._settings,
            self._state,
            self._p_prev,
            self._q_prev,
            self._filters,
            self._row,
        )
        return self._row.copy()


@kernel
def _invariant_step(
    t: float,
    p: np.ndarray,
    q: np.ndarray,
    d: int,
    settings: np.ndarray,
    state: np.ndarray,
    p_prev: np.ndarray,
    q_prev: np.ndarray,
    filters: np.ndarray,
    row: np.ndarray,
) -> None:
    """:meth:`InvariantFeatureStream.update_arrays` compiled: advances the stream's
    ``state``, last sample and ``filters`` in place and writes the new ``row`` (the
    class docstring's definitions; in Python each sample cost ~40 µs of interpreter
    overhead, compiled ~3 µs)."""
    filter_time, slow_filter_time, scale_time = settings[0], settings[1], settings[2]
    prior_time, distance_time, kappa = settings[3], settings[4], settings[5]
    o = 1 - d
    distance = max(_distance(p[d], p[o]), 1e-9)
    if state[0] == 0.0:
        state[0], state[1], state[2] = 1.0, t, t
        state[3] = state[4] = distance
    else:
        dt = t - state[1]
        if not dt > 0.0:
            return  # the previous row stands
        state[1] = t
        a_fast = 1.0 - math.exp(-dt / filter_time)
        a_slow = 1.0 - math.exp(-dt / slow_filter_time)
        for side in (d, o):
            f = filters[side]
            wx, wy, wz = _world_rotvec(q_prev[side], q[side])
            for i in range(3):
                v = (p[side, i] - p_prev[side, i]) / dt
                w = (wx, wy, wz)[i] / dt
                for stage, x, a in ((0, v, a_fast), (1, v, a_slow), (2, w, a_fast)):
                    f[2 * stage, i] += a * (x - f[2 * stage, i])
                    f[2 * stage + 1, i] += a * (f[2 * stage, i] - f[2 * stage + 1, i])
        elapsed = t - state[2]
        a_scale = min(1.0, dt / min(scale_time, prior_time + elapsed))
        a_short = min(1.0, dt / min(distance_time, dt + elapsed))
        state[3] += a_scale * (distance - state[3])
        state[4] += a_short * (distance - state[4])
        fd, fo = filters[d], filters[o]
        state[5] += a_scale * (max(_length(fd[1]), _length(fo[1])) - state[5])
        state[6] += a_scale * (max(_length(fd[5]), _length(fo[5])) - state[6])
    p_prev[:, :] = p
    q_prev[:, :] = q
    fd, fo = filters[d], filters[o]
    s_v, s_w = max(state[5], 1e-6), max(state[6], 1e-6)
    u_d, u_o, w_d, w_o = fd[1], fo[1], fd[5], fo[5]
    su_d, su_o = _length(u_d), _length(u_o)
    sU_d, sU_o = _length(fd[3]), _length(fo[3])
    sw_d, sw_o = _length(w_d), _length(w_o)
    speed_sum = su_d + su_o + kappa * s_v
    closing = 0.0
    for i in range(3):
        closing += (p[d, i] - p[o, i]) / distance * (u_d[i] - u_o[i])
    row[0] = math.log(distance / state[3])
    row[1] = math.log(distance / state[4])
    row[2] = closing / speed_sum
    row[3] = math.log(su_d / s_v + kappa)
    row[4] = math.log(su_o / s_v + kappa)
    row[5] = math.log(sU_d / s_v + kappa)
    row[6] = math.log(sU_o / s_v + kappa)
    row[7] = (sU_d - sU_o) / (sU_d + sU_o + kappa * s_v)
    row[8] = _distance(u_d, u_o) / speed_sum
    row[9] = math.log(sw_d / s_w + kappa)
    row[10] = math.log(sw_o / s_w + kappa)
    row[11] = _distance(w_d, w_o) / (sw_d + sw_o + kappa * s_w)
    row[12] = fd[3, 0] / (sU_d + kappa * s_v)
    row[13] = fo[3, 0] / (sU_o + kappa * s_v)


@kernel
def _length(v: np.ndarray) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


@kernel
def _distance(a: np.ndarray, b: np.ndarray) -> float:
    x, y, z = a[0] - b[0], a[1] - b[1], a[2] - b[2]
    return math.sqrt(x * x + y * y + z * z)


@kernel
def _world_rotvec(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """log(b ⊗ a⁻¹): the world-frame rotation vector [rad] taking orientation a to b
    (unit quaternions x, y, z, w), the short way round."""
    ax, ay, az, aw = -a[0], -a[1], -a[2], a[3]
    bx, by, bz, bw = b[0], b[1], b[2], b[3]
    x = bw * ax + bx * aw + by * az - bz * ay
    y = bw * ay - bx * az + by * aw + bz * ax
    z = bw * az + bx * ay - by * ax + bz * aw
    w = bw * aw - bx * ax - by * ay - bz * az
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    norm = math.sqrt(x * x + y * y + z * z)
    if norm < 1e-12:
        return 2.0 * x, 2.0 * y, 2.0 * z
    k = 2.0 * math.atan2(norm, w) / norm
    return k * x, k * y, k * z


MAX_CLOCK_GAP = 0.25  # [s] a longer gap between valid samples re-anchors the clock


class TempoEstimate:
    """The operator's tempo ρ, estimated online from the hands' motion, for the
    ``"operator"`` model clock.

    Why: the LSTM's dynamics are per tick, so a person who moves at half speed shows it
    the same movement stretched over twice as many ticks; augmentation over tempo only
    teaches it to tolerate that (−3 to −10 points of core accuracy at time ×2). A rate
    with units 1/s that is invariant to the operator's size is r = S / D, S the running
    mean of the faster hand's slow-filtered speed (τ_s) and D the running mean of the
    hands' distance (both with the τ of ``scale_time`` and the prior rule of
    :class:`InvariantFeatureStream`; the prior is r = r₀). Scaling time by k scales r by
    1/k, scaling positions leaves it unchanged; on family B's test operators its
    logarithm follows the generator's own tempo draw with correlation 0.89. Then
    ρ = clip(r / r₀, 1 / ``tempo_range``, ``tempo_range``) (r₀ = ``tempo_reference``),
    and operator time advances by ρ Δt.

    r₀ = 0.28/s is about the median r of the slowest training source, the scenarios'
    closed-loop operator, so nobody is seen in fewer ticks per movement than on the wall
    clock and onsets are not recognised later (with r₀ = 0.55/s, family A's median, the
    scenarios' onset latency went from 200 to 370 ms). The price is CPU: a family-A
    person (ρ ≈ 2) costs two LSTM steps per 100 Hz sample.
    """

    def __init__(self, config: FeatureConfig) -> None:
        c = config
        self._settings = np.array(
            [c.slow_filter_time, c.scale_time, c.prior_time, c.tempo_reference, c.tempo_range]
            + [WORKSPACE_BOUND]
        )
        self.reset()

    def reset(self) -> None:
        # started (0: no, 1: yes, 2: restarted), t of the last sample, t − elapsed
        # operator time, D, S, ρ
        self._state = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
        self._p_prev = np.zeros((2, 3))
        self._filters = np.zeros((2, 2, 3))  # per hand: slow stage 1, slow stage 2

    def restart(self) -> None:
        """Forget the velocity history but keep the scales and ρ (after a tracker jump
        the motion across the gap is not motion, and the person's tempo is unchanged)."""
        if self._state[0] != 0.0:
            self._state[0] = 2.0
            self._filters[:] = 0.0

    @property
    def rho(self) -> float:
        """ρ [-] after the last sample (1 before the first)."""
        return float(self._state[5])

    def update(self, t: float, position: np.ndarray) -> float:
        """ρ after the valid sample at wall time ``t`` [s], positions (2, 3) [m]. A sample
        with a non-finite position or one beyond :data:`~qp_bimanual.hands.WORKSPACE_BOUND`
        leaves ρ and the scales as they are (the clock never stalls on one)."""
        _tempo_step(float(t), position, self._settings, self._state, self._p_prev, self._filters)
        return float(self._state[5])


@kernel
def _tempo_step(
    t: float,
    p: np.ndarray,
    settings: np.ndarray,
    state: np.ndarray,
    p_prev: np.ndarray,
    filters: np.ndarray,
) -> None:
    """:meth:`TempoEstimate.update`, compiled: advances ``state``, the last sample and
    ``filters`` in place."""
    slow_filter_time, scale_time, prior_time = settings[0], settings[1], settings[2]
    reference, limit, bound = settings[3], settings[4], settings[5]
    for side in range(2):
        for i in range(3):
            if not abs(p[side, i]) <= bound:  # non-finite or absurd: no tempo evidence,
                if state[0] != 0.0:  # and the next sample restarts the velocity history
                    state[0] = 2.0
                    filters[:, :, :] = 0.0
                return
    distance = max(_distance(p[0], p[1]), 1e-9)
    if state[0] == 0.0:
        state[0], state[1], state[2] = 1.0, t, t
        state[3], state[4] = distance, reference * distance
    elif state[0] == 2.0:  # restarted: this sample only starts the velocity history
        if not t > state[1]:
            return
        state[0] = 1.0
        state[2] += t - state[1]  # the gap adds no operator time
        state[1] = t
    else:
        dt = t - state[1]
        if not dt > 0.0:
            return
        state[1] = t
        # the filter and the running means forget in operator time (ρ Δt), so that their
        # view of a movement does not depend on its tempo
        dtau = state[5] * dt
        a_slow = 1.0 - math.exp(-dtau / slow_filter_time)
        speed = 0.0
        for side in range(2):
            f = filters[side]
            for i in range(3):
                v = (p[side, i] - p_prev[side, i]) / dt
                f[0, i] += a_slow * (v - f[0, i])
                f[1, i] += a_slow * (f[0, i] - f[1, i])
            speed = max(speed, _length(f[1]))
        state[2] += dt - dtau  # elapsed operator time: t − state[2]
        a_scale = min(1.0, dtau / min(scale_time, prior_time + t - state[2]))
        state[3] += a_scale * (distance - state[3])
        state[4] += a_scale * (speed - state[4])
        rate = state[4] / max(state[3], 1e-9)
        state[5] = min(max(rate / reference, 1.0 / limit), limit)
    p_prev[:, :] = p


class ClockedFeatureStream:
    """Feature rows on a fixed model clock, whatever the input rate.

    The LSTM's dynamics are per step, so a model trained at 100 Hz would see a 50 Hz
    recording in slow motion. Valid samples are therefore resampled onto the clock
    τ₀ + k / ``rate_hz`` (τ₀: the first valid sample): positions linearly, orientations
    by slerp, q(s) = q_a ⊗ exp(s · log(q_a⁻¹ q_b)), between the two valid samples around
    each tick. A sample at time t_b emits the ticks τ_a < τ_k ≤ τ_b (none, one or
    several), so the resampling is causal and adds no delay; at the model's own rate
    every sample is exactly one tick. After a gap longer than :data:`MAX_CLOCK_GAP`
    (tracking loss), the clock re-anchors at the next valid sample instead of emitting a
    burst of interpolated ticks. :func:`clocked_features` is this stream run over a
    whole recording, so batch and online results are identical.

    τ is wall time with the ``"wall"`` clock. With the ``"operator"`` clock it is
    operator time, τ_b = τ_a + ρ_a (t_b − t_a) (ρ from :class:`TempoEstimate`, as it
    stood at sample a), and the feature stream runs on it too (its filters and running
    means forget in operator time), so a recording replayed at any constant tempo
    within the clip range gives the same rows once the estimate has settled. Ticks are
    reported at their wall times.
    """

    def __init__(self, rate_hz: float, config: FeatureConfig | None = None) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ConfigError(f"ClockedFeatureStream: rate_hz must be > 0, got {rate_hz!r}")
        self.period = 1.0 / rate_hz  # [s] (of the clock's time)
        self.config = config or FeatureConfig()
        self.features = self.config.stream()
        self.tempo = TempoEstimate(self.config) if self.config.clock == "operator" else None
        self.reset()

    def reset(self) -> None:
        """Start afresh: the features, the clock and the tempo estimate."""
        self.restart()
        if self.tempo is not None:
            self.tempo.reset()

    def restart(self) -> None:
        """Restart the features and the clock at the next valid sample, keeping the tempo
        estimate (after a tracker jump the person's tempo is unchanged)."""
        if self.tempo is not None:
            self.tempo.restart()
        self.features.reset()
        self._prev: tuple[float, float, np.ndarray, np.ndarray] | None = None  # t, τ, p, q
        self._t0 = 0.0  # clock anchor (τ) [s]
        self._k = 0  # next tick index

    def update(self, frame: HandFrame) -> list[tuple[float, np.ndarray]]:
        """(tick time [s], feature row (6,)) for every clock tick this sample completes."""
        if not frame.all_valid:
            return []
        return self.update_arrays(frame.t, frame.position, frame.quaternion)

    def update_arrays(
        self, t: float, position: np.ndarray, quaternion: np.ndarray
    ) -> list[tuple[float, np.ndarray]]:
        """As :meth:`update`, from a valid sample's time [s], (2, 3) positions [m] and
        (2, 4) unit quaternions."""
        prev = self._prev
        if prev is not None and not t > prev[0]:
            return []
        if self.tempo is None:
            tau = t
        else:
            tau = t if prev is None else prev[1] + self.tempo.rho * (t - prev[0])
            self.tempo.update(t, position)
        p = np.array(position, dtype=float)  # copies: the caller may reuse its arrays
        q = np.array(quaternion, dtype=float)
        self._prev = (t, tau, p, q)
        if prev is None or t - prev[0] > MAX_CLOCK_GAP:
            self._t0, self._k = tau, 1
            return [(t, self.features.update_arrays(tau, p, q))]
        ta, tau_a, pa, qa = prev
        out = []
        while (tk := self._t0 + self._k * self.period) <= tau + 1e-9:
            s = (tk - tau_a) / (tau - tau_a)
            if s >= 1.0 - 1e-9:  # the sample itself (exact at the model's own rate)
                pk, qk = p, q
            else:
                pk, qk = np.empty((2, 3)), np.empty((2, 4))
                _interpolate_hands(pa, qa, p, q, s, pk, qk)
            wall = tk if self.tempo is None else ta + s * (t - ta)
            out.append((wall, self.features.update_arrays(tk, pk, qk)))
            self._k += 1
        return out


@kernel
def _interpolate_hands(
    pa: np.ndarray,
    qa: np.ndarray,
    pb: np.ndarray,
    qb: np.ndarray,
    s: float,
    p_out: np.ndarray,
    q_out: np.ndarray,
) -> None:
    """Both hands at the fraction ``s`` from sample a to sample b, written into ``p_out``
    (2, 3) and ``q_out`` (2, 4): positions linearly, orientations by slerp, q_a ⊗
    exp(s · log(q_a⁻¹ q_b)) the short way round (unit quaternions x, y, z, w)."""
    for h in range(2):
        for i in range(3):
            p_out[h, i] = pa[h, i] + s * (pb[h, i] - pa[h, i])
        ax, ay, az, aw = qa[h, 0], qa[h, 1], qa[h, 2], qa[h, 3]
        bx, by, bz, bw = qb[h, 0], qb[h, 1], qb[h, 2], qb[h, 3]
        # r = a⁻¹ ⊗ b
        x = aw * bx - ax * bw - ay * bz + az * by
        y = aw * by + ax * bz - ay * bw - az * bx
        z = aw * bz - ax * by + ay * bx - az * bw
        w = aw * bw + ax * bx + ay * by + az * bz
        if w < 0.0:
            x, y, z, w = -x, -y, -z, -w
        norm = math.sqrt(x * x + y * y + z * z)
        half = s * math.atan2(norm, w)  # s · (rotation angle / 2)
        k = math.sin(half) / norm if norm > 1e-12 else s
        x, y, z, w = k * x, k * y, k * z, math.cos(half)
        q_out[h, 0] = aw * x + ax * w + ay * z - az * y
        q_out[h, 1] = aw * y - ax * z + ay * w + az * x
        q_out[h, 2] = aw * z + ax * y - ay * x + az * w
        q_out[h, 3] = aw * w - ax * x - ay * y - az * z


def clocked_features(
    t: np.ndarray,
    position: np.ndarray,
    quaternion: np.ndarray,
    rate_hz: float,
    config: FeatureConfig | None = None,
    valid: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A recording's features on the model clock (see :class:`ClockedFeatureStream`):
    (tick times (K,) [s], rows (K, 6), ``sample_tick`` (N,)), where ``sample_tick[i]`` is
    the last tick emitted at or before sample i (−1 before the first)."""
    n = len(t)
    ok = _valid_samples("clocked_features", n, position, quaternion, valid)
    stream = ClockedFeatureStream(rate_hz, config)
    ticks: list[float] = []
    rows: list[np.ndarray] = []
    sample_tick = np.empty(n, dtype=int)
    for i in range(n):
        if ok[i]:
            for tk, row in stream.update_arrays(float(t[i]), position[i], quaternion[i]):
                ticks.append(tk)
                rows.append(row)
        sample_tick[i] = len(ticks) - 1
    width = (config or FeatureConfig()).n_features
    table = np.array(rows) if rows else np.zeros((0, width))
    return np.array(ticks), table, sample_tick


def _angle(a: list[float], b: list[float]) -> float:
    """‖log(a⁻¹ b)‖ [rad] for unit quaternions (x, y, z, w) given as floats."""
    x, y, z, w = _relative(a, b)
    return 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(w))


def _relative(a: list[float], b: list[float]) -> tuple[float, float, float, float]:
    """a⁻¹ ⊗ b for unit quaternions (x, y, z, w) given as floats, a⁻¹ = (−ax, −ay, −az, aw)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx - ax * bw - ay * bz + az * by,
        aw * by + ax * bz - ay * bw - az * bx,
        aw * bz - ax * by + ay * bx - az * bw,
        aw * bw + ax * bx + ay * by + az * bz,
    )


# -- bilateral filter (SPEC eqs. 3–6) -----------------------------------------------------
@dataclass(frozen=True)
class BilateralFilterConfig:
    """Bilateral smoothing of recorded hand poses.

    Each hand's position at sample t is replaced by the weighted mean of the positions
    p_v, v ∈ [t − Θ, t + Θ] (causal: [t − Θ, t]), with weights
    γ_r(‖p_v − p_t‖) · γ_s(|t_v − t|), γ(x) = exp(−x² / 2σ²); orientations the same on
    the quaternion log-maps relative to q_t: q̂_t = q_t ⊗ exp(Σ w_v log(q_t⁻¹ q_v) / Σ w_v),
    range weight on ‖log(q_t⁻¹ q_v)‖. The range kernels keep fast, real motion (a large
    change between neighbours gets little weight) while smoothing tremor and noise.

    Attributes:
        half_window: Θ [s]
        sigma_time: σ_s [s]
        sigma_position: σ_r of positions [m]
        sigma_rotation: σ_r of orientations [rad]
    """

    half_window: float = 0.05  # [s]
    sigma_time: float = 0.025  # [s]
    sigma_position: float = 0.005  # [m]
    sigma_rotation: float = 0.05  # [rad]

    def __post_init__(self) -> None:
        for name in ("half_window", "sigma_time", "sigma_position", "sigma_rotation"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"BilateralFilterConfig.{name} must be > 0, got {value!r}")


def bilateral_filter(
    t: np.ndarray,
    position: np.ndarray,
    quaternion: np.ndarray,
    config: BilateralFilterConfig | None = None,
    causal: bool = False,
    valid: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Filtered (positions (N, 2, 3), quaternions (N, 2, 4)) of one recording (filter
    each recording separately). Invalid hands neither contribute nor change."""
    config = config or BilateralFilterConfig()
    t = np.asarray(t, dtype=float)
    n = len(t)
    ok = np.ones((n, 2), dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    lo = np.searchsorted(t, t - config.half_window - 1e-12, side="left")
    hi = np.arange(n) if causal else np.searchsorted(t, t + config.half_window + 1e-12, "right") - 1
    width = int((hi - lo).max()) + 1 if n else 0
    offsets = np.arange(width)
    neighbour = lo[:, None] + offsets[None, :]  # (N, K)
    in_window = neighbour <= hi[:, None]
    neighbour = np.minimum(neighbour, n - 1)
    dt = t[neighbour] - t[:, None]
    w_time = np.exp(-0.5 * (dt / config.sigma_time) ** 2) * in_window
    out_p = np.array(position, dtype=float)
    out_q = np.array(quaternion, dtype=float)
    for side in (Side.LEFT, Side.RIGHT):
        mask = w_time * ok[neighbour, side]
        centre_ok = ok[:, side]
        p = position[:, side]
        p_nb = p[neighbour]  # (N, K, 3)
        dp = p_nb - p[:, None, :]
        w = mask * np.exp(-0.5 * np.sum(dp * dp, axis=-1) / config.sigma_position**2)
        total = w.sum(axis=1)
        use = centre_ok & (total > 0)
        out_p[use, side] = np.einsum("nk,nkd->nd", w[use], p_nb[use]) / total[use, None]
        q = quaternion[:, side]
        rel = quat_log(_qmul(quat_conjugate(q)[:, None, :], q[neighbour]))  # (N, K, 3)
        w = mask * np.exp(-0.5 * np.sum(rel * rel, axis=-1) / config.sigma_rotation**2)
        total = w.sum(axis=1)
        use = centre_ok & (total > 0)
        mean = np.einsum("nk,nkd->nd", w[use], rel[use]) / total[use, None]
        out_q[use, side] = _qmul(q[use], quat_exp(mean))
    return out_p, out_q


class CausalBilateralFilter:
    """Online form of :func:`bilateral_filter` with ``causal=True``: one sample in, its
    filtered poses out, equal to the batch result on the same samples (tested). Only the
    newest sample is computed each call (its window is the last Θ seconds)."""

    def __init__(self, config: BilateralFilterConfig | None = None) -> None:
        self.config = config or BilateralFilterConfig()
        self.reset()

    def reset(self) -> None:
        self._t: list[float] = []
        self._p: list[np.ndarray] = []
        self._q: list[np.ndarray] = []
        self._ok: list[np.ndarray] = []

    def update(self, frame: HandFrame) -> HandFrame:
        """The filtered frame (invalid hands pass through unchanged)."""
        c = self.config
        horizon = frame.t - c.half_window - 1e-12
        while self._t and self._t[0] < horizon:
            for buffer in (self._t, self._p, self._q, self._ok):
                del buffer[0]
        self._t.append(frame.t)
        self._p.append(frame.position)
        self._q.append(frame.quaternion)
        self._ok.append(frame.valid)
        dt = np.array(self._t) - frame.t  # (K,)
        w_time = np.exp(-0.5 * (dt / c.sigma_time) ** 2)
        p_nb, q_nb, ok = np.stack(self._p), np.stack(self._q), np.stack(self._ok)
        position = np.array(frame.position, dtype=float)
        quaternion = np.array(frame.quaternion, dtype=float)
        for side in (Side.LEFT, Side.RIGHT):
            if not frame.valid[side]:
                continue
            mask = w_time * ok[:, side]
            dp = p_nb[:, side] - frame.position[side]
            w = mask * np.exp(-0.5 * np.sum(dp * dp, axis=-1) / c.sigma_position**2)
            position[side] = w @ p_nb[:, side] / w.sum()
            rel = quat_log(_qmul(quat_conjugate(frame.quaternion[side]), q_nb[:, side]))
            w = mask * np.exp(-0.5 * np.sum(rel * rel, axis=-1) / c.sigma_rotation**2)
            quaternion[side] = _qmul(frame.quaternion[side], quat_exp(w @ rel / w.sum()))
        return HandFrame(
            frame.t, position, quaternion, frame.valid, frame.label, frame.invalid_reason
        )
