"""``qp-bimanual modes``: each assistance mode in isolation, ON versus OFF.

Every experiment drives the controller with a scripted, noisy *simulated* operator
(deterministic seed) and oracle action labels, once with only the targeted mode
enabled (ON) and once with every mode disabled (OFF, plain mimicry), and reports the
metric the mode exists to improve:

* ``fixed_offset``: a 5 s two-handed carry while each hand wobbles independently (1 cm,
  3°) → max deviation of the end effectors' relative pose from its value at activation.
* ``hold_still``: the left hand stirs for 5 s while the static right hand drifts 2 cm and
  trembles → max drift of the held (right) end effector from its activation pose.
* ``self_handover``: the hands come together to touching and part, with the robot's
  hands 30 % farther apart than the operator's at the start → robot end-effector
  distance, and its mismatch with the operator's hand distance, while the hands touch.
* ``seeking``: the right hand reaches fast toward the edge of the workspace while the
  left carries small noise, the torso shared → seeking-hand tracking error.

These are simulated operators, not people: the numbers characterise the controller.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from qp_bimanual.backends.groove import GrooveConfig
from qp_bimanual.command import Command
from qp_bimanual.controller import ControllerConfig, SharedController
from qp_bimanual.errors import ConfigError
from qp_bimanual.geometry import axis_angle_to_matrix, matrix_to_quat, pose_inverse, rotation_angle
from qp_bimanual.hands import SIDES, HandFrame, Side
from qp_bimanual.operators.primitives import min_jerk
from qp_bimanual.policy import AssistanceConfig, AssistanceFlags
from qp_bimanual.robot import DEFAULT_ROBOT, LoadedRobot, load_robot

DT = 0.01  # [s] control tick of the experiments
LEAD_IN = 0.5  # [s] of null action before the mode engages
HAND_SEPARATION = 0.27  # [m] operator hand distance at rest (≈ the default robot's palms)


@dataclass(frozen=True)
class Script:
    """A simulated operator: per-tick hand poses (tracking frame) and oracle labels."""

    position: np.ndarray  # (N, 2, 3) [m]
    rotation: np.ndarray  # (N, 2, 3, 3)
    labels: list[str]
    mode_start: int  # tick at which the targeted action begins

    def frames(self) -> list[HandFrame]:
        out = []
        for k in range(len(self.labels)):
            quat = np.stack([matrix_to_quat(self.rotation[k, s]) for s in SIDES])
            out.append(HandFrame.from_poses(k * DT, self.position[k], quat, self.labels[k]))
        return out


def smooth_noise(
    rng: np.random.Generator,
    t: np.ndarray,
    amplitude: float,
    dims: int = 3,
    f_min: float = 0.2,
    f_max: float = 1.0,
) -> np.ndarray:
    """(len(t), dims) band-limited wobble: per axis a sum of three sines (random
    frequency in [f_min, f_max] Hz and phase), peak |value| ≤ ``amplitude``."""
    out = np.zeros((len(t), dims))
    for d in range(dims):
        weights = rng.dirichlet(np.ones(3))
        for w in weights:
            f, phase = rng.uniform(f_min, f_max), rng.uniform(0, 2 * math.pi)
            out[:, d] += amplitude * w * np.sin(2 * math.pi * f * t + phase)
    return out


def _rotations(rotvec: np.ndarray) -> np.ndarray:
    """(N, 3, 3) from (N, 3) rotation vectors [rad]."""
    out = np.empty((len(rotvec), 3, 3))
    for k, v in enumerate(rotvec):
        angle = float(np.linalg.norm(v))
        out[k] = axis_angle_to_matrix(v / angle, angle) if angle > 1e-12 else np.eye(3)
    return out


def _rest(n: int, separation: float = HAND_SEPARATION) -> np.ndarray:
    p = np.zeros((n, 2, 3))
    p[:, :, 0] = 0.35
    p[:, :, 2] = 1.0
    p[:, Side.LEFT, 1] = separation / 2
    p[:, Side.RIGHT, 1] = -separation / 2
    return p


def _ramp(t: np.ndarray, start: float, duration: float) -> np.ndarray:
    """Min-jerk 0 → 1 between ``start`` and ``start + duration`` [s]."""
    return min_jerk((np.asarray(t) - start) / duration)


def fixed_offset_script(seed: int, duration: float = 5.0) -> Script:
    """Carry a rigid object 5 s (lift 10 cm, 12 cm to the side, 20° yaw) with independent
    1 cm / 3° wobble on each hand."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(round((LEAD_IN + duration) / DT))) * DT
    s = _ramp(t, LEAD_IN, duration)
    centre = np.stack([np.full_like(s, 0.35), -0.12 * s, 1.0 + 0.10 * np.sin(math.pi * s)], axis=1)
    yaw = math.radians(20.0) * s
    position = np.empty((len(t), 2, 3))
    rotation = np.empty((len(t), 2, 3, 3))
    for side, sign in ((Side.LEFT, 1.0), (Side.RIGHT, -1.0)):
        offset = (
            np.stack([-np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)], axis=1)
            * sign
            * HAND_SEPARATION
            / 2
        )
        wobble = smooth_noise(rng, t, 0.01)
        position[:, side] = centre + offset + wobble
        rotvec = np.zeros((len(t), 3))
        rotvec[:, 2] = yaw
        rotation[:, side] = _rotations(rotvec + smooth_noise(rng, t, math.radians(3.0)))
    labels = ["null" if x < LEAD_IN else "fixed_offset" for x in t]
    return Script(position, rotation, labels, int(round(LEAD_IN / DT)))


def hold_still_script(seed: int, duration: float = 5.0) -> Script:
    """The left hand stirs (6 × 3 cm horizontal loops at 1 Hz) while the static right
    hand drifts 2 cm and trembles (1 mm, 1° at 8–12 Hz)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(round((LEAD_IN + duration) / DT))) * DT
    active = np.clip((t - LEAD_IN) / duration, 0.0, 1.0)
    position = _rest(len(t))
    phase = 2 * math.pi * 1.0 * np.maximum(t - LEAD_IN, 0.0)
    stir = 0.06 * _ramp(t, LEAD_IN, 0.5)
    position[:, Side.LEFT, 0] += stir * np.sin(phase)
    position[:, Side.LEFT, 1] += stir * (1 - np.cos(phase)) * 0.5
    drift_direction = rng.normal(size=3)
    drift_direction /= np.linalg.norm(drift_direction)
    position[:, Side.RIGHT] += 0.02 * active[:, None] * drift_direction
    position[:, Side.RIGHT] += smooth_noise(rng, t, 0.001, f_min=8.0, f_max=12.0)
    rotation = np.tile(np.eye(3), (len(t), 2, 1, 1))
    rotation[:, Side.RIGHT] = _rotations(
        smooth_noise(rng, t, math.radians(1.0), f_min=8.0, f_max=12.0)
    )
    labels = ["null" if x < LEAD_IN else "right_hand_fixed" for x in t]
    return Script(position, rotation, labels, int(round(LEAD_IN / DT)))


def self_handover_script(
    seed: int, robot_separation: float, touch_distance: float, width_ratio: float = 1.3
) -> Script:
    """Hands start ``robot_separation / width_ratio`` apart, come together fast and ease
    into touching (1.2 s), touch for 0.8 s, then part at moderate speed (1.5 s)."""
    rng = np.random.default_rng(seed)
    approach, touch, part = 1.2, 0.8, 1.5
    t = np.arange(int(round((LEAD_IN + approach + touch + part) / DT))) * DT
    d0 = robot_separation / width_ratio
    closing = _ramp(t, LEAD_IN, approach) - _ramp(t, LEAD_IN + approach + touch, part)
    separation = d0 - (d0 - touch_distance) * closing
    position = _rest(len(t))
    position[:, Side.LEFT, 1] = separation / 2
    position[:, Side.RIGHT, 1] = -separation / 2
    for side in SIDES:
        position[:, side] += smooth_noise(rng, t, 0.001)
    rotation = np.tile(np.eye(3), (len(t), 2, 1, 1))
    labels = ["null" if x < LEAD_IN else "self_handover" for x in t]
    return Script(position, rotation, labels, int(round(LEAD_IN / DT)))


SEEK_REACH_TIME = 0.6  # [s]
SEEK_SETTLE_TIME = 0.4  # [s] velocity-limited catch-up after the reach, not scored


def seeking_script(seed: int, reach: tuple[float, float, float] = (0.40, 0.0, 0.0)) -> Script:
    """The right hand reaches ``reach`` [m] out (default 40 cm forward, past what the arm
    reaches without turning the shared waist) in 0.6 s and stays there 1.4 s while the
    left hand stays put with 2 mm of noise."""
    rng = np.random.default_rng(seed)
    duration = 2.0
    t = np.arange(int(round((LEAD_IN + duration) / DT))) * DT
    position = _rest(len(t))
    position[:, Side.RIGHT] += _ramp(t, LEAD_IN, SEEK_REACH_TIME)[:, None] * np.array(reach)
    position[:, Side.LEFT] += smooth_noise(rng, t, 0.002)
    rotation = np.tile(np.eye(3), (len(t), 2, 1, 1))
    labels = ["null" if x < LEAD_IN else "right_hand_seeking" for x in t]
    return Script(position, rotation, labels, int(round(LEAD_IN / DT)))


def run_script(
    robot: LoadedRobot,
    script: Script,
    assistance: AssistanceConfig,
    backend: str = "qp",
    groove: GrooveConfig | None = None,
) -> list[Command]:
    """Drive a fresh controller (IK ``backend``) through ``script`` with its oracle
    labels."""
    config = ControllerConfig(
        dt=DT, assistance=assistance, backend=backend, groove=groove or GrooveConfig()
    )
    controller = SharedController(robot, config)
    return [
        controller.step(frame, t=frame.t, action=frame.label or "null") for frame in script.frames()
    ]


def _health(commands: list[Command]) -> dict[str, int]:
    """Failure counters of a run (all expected 0)."""
    d = [c.diagnostics for c in commands]
    return {
        "qp_failures": sum(x.qp_status != "ok" for x in d),
        "limit_violations": sum(x.limit_violations for x in d),
        "velocity_violations": sum(x.velocity_violations for x in d),
        "arbitration_failures": sum(x.arbitration_ok is False for x in d),
    }


def fixed_offset_metric(commands: list[Command], script: Script) -> dict[str, float]:
    """Max deviation of EE_r⁻¹ EE_l from its value at activation (mm, deg)."""
    rel = [pose_inverse(c.T_world_ee[Side.RIGHT]) @ c.T_world_ee[Side.LEFT] for c in commands]
    ref = rel[script.mode_start]
    pos = max(np.linalg.norm(r[:3, 3] - ref[:3, 3]) for r in rel[script.mode_start :])
    ang = max(rotation_angle(ref[:3, :3].T @ r[:3, :3]) for r in rel[script.mode_start :])
    return {
        "relative_position_deviation_mm": 1e3 * pos,
        "relative_orientation_deviation_deg": math.degrees(ang),
    }


def hold_still_metric(commands: list[Command], script: Script) -> dict[str, float]:
    """Max drift of the held (right) end effector from its pose at activation (mm, deg)."""
    T = [c.T_world_ee[Side.RIGHT] for c in commands[script.mode_start :]]
    pos = max(np.linalg.norm(x[:3, 3] - T[0][:3, 3]) for x in T)
    ang = max(rotation_angle(T[0][:3, :3].T @ x[:3, :3]) for x in T)
    return {"held_ee_drift_mm": 1e3 * pos, "held_ee_rotation_deg": math.degrees(ang)}


def self_handover_metric(
    commands: list[Command], script: Script, touch_distance: float
) -> dict[str, float]:
    """Robot EE distance while the operator's hands touch (the last tick of the touch),
    its mismatch with the operator's hand distance, and the distance of the goals the
    robot tracked (what the arbitration controls; the EEs can stop short of them where
    collision geometry meets the self-collision margin) (mm)."""
    operator = np.linalg.norm(script.position[:, 0] - script.position[:, 1], axis=1)
    touching = np.flatnonzero(operator <= touch_distance + 1e-3)
    k = int(touching[-1]) if len(touching) else int(np.argmin(operator))
    robot = float(
        np.linalg.norm(commands[k].T_world_ee[0, :3, 3] - commands[k].T_world_ee[1, :3, 3])
    )
    goal = commands[k].T_world_goal
    return {
        "ee_distance_at_touch_mm": 1e3 * robot,
        "operator_distance_at_touch_mm": 1e3 * float(operator[k]),
        "distance_mismatch_mm": 1e3 * abs(robot - float(operator[k])),
        "goal_distance_at_touch_mm": 1e3 * float(np.linalg.norm(goal[0, :3, 3] - goal[1, :3, 3])),
    }


def seeking_metric(commands: list[Command], script: Script) -> dict[str, float]:
    """Position error (mm) of the seeking (right) and the other EE once the reach has
    ended and settled (during the reach both runs are equally bound by the velocity
    limits)."""
    start = script.mode_start + int(round((SEEK_REACH_TIME + SEEK_SETTLE_TIME) / DT))
    err = np.array([c.diagnostics.position_error_m for c in commands[start:]])
    return {
        "seeking_error_mean_mm": 1e3 * float(err[:, Side.RIGHT].mean()),
        "seeking_error_max_mm": 1e3 * float(err[:, Side.RIGHT].max()),
        "other_error_mean_mm": 1e3 * float(err[:, Side.LEFT].mean()),
    }


@dataclass(frozen=True)
class ModeTarget:
    """Acceptance target of one experiment, checked on the ON run: value <= limit."""

    metric: str
    limit: float
    unit: str

    def met(self, value: float) -> bool:
        return value <= self.limit


MODE_NAMES: tuple[str, ...] = ("fixed_offset", "hold_still", "self_handover", "seeking")
TARGETS: dict[str, tuple[ModeTarget, ...]] = {
    "fixed_offset": (
        ModeTarget("relative_position_deviation_mm", 1.0, "mm"),
        ModeTarget("relative_orientation_deviation_deg", 0.5, "deg"),
    ),
    "hold_still": (ModeTarget("held_ee_drift_mm", 2.0, "mm"),),
    "self_handover": (ModeTarget("distance_mismatch_mm", 10.0, "mm"),),
    # ON must track the seeking hand better than OFF, by more than numerical noise
    "seeking": (ModeTarget("on_off_ratio", 0.99, ""),),
}
HEALTH_KEYS: tuple[str, ...] = (
    "qp_failures",
    "limit_violations",
    "velocity_violations",
    "arbitration_failures",
)


def run_modes(
    robot_name: str | None = None,
    seed: int = 0,
    modes: list[str] | None = None,
    backend: str = "qp",
    groove: GrooveConfig | None = None,
) -> dict:
    """Run the experiments (all, or ``modes``) on the IK ``backend`` (the hard
    fixed-offset variant is the QP's only). Returns ``{mode: {"on": {metric: value,
    ...}, "off": {...}, ["on_hard": {...} (fixed_offset, hard relative pose),]
    ["on_off_ratio": r,] "targets": {metric: {"limit", "unit", "value", "met"}}}, ...,
    "meta": {"robot", "seed", "dt_s", "simulated_operator", "backend"}}``; metric names end
    in their unit (``_mm``, ``_deg``)."""
    unknown = set(modes or ()) - set(MODE_NAMES)
    if unknown:
        raise ConfigError(f"unknown experiments {sorted(unknown)}; known: {list(MODE_NAMES)}")
    robot = load_robot(robot_name or DEFAULT_ROBOT)
    handover = AssistanceConfig().self_handover
    separation = float(
        np.linalg.norm(robot.T_world_ee(Side.LEFT)[:3, 3] - robot.T_world_ee(Side.RIGHT)[:3, 3])
    )
    experiments: dict[str, tuple[Callable[[], Script], Callable[[list[Command], Script], dict]]] = {
        "fixed_offset": (lambda: fixed_offset_script(seed), fixed_offset_metric),
        "hold_still": (lambda: hold_still_script(seed), hold_still_metric),
        "self_handover": (
            lambda: self_handover_script(seed, separation, handover.touch_distance),
            lambda c, s: self_handover_metric(c, s, handover.touch_distance),
        ),
        "seeking": (lambda: seeking_script(seed), seeking_metric),
    }
    results: dict = {}
    for name in modes or MODE_NAMES:
        make_script, metric = experiments[name]
        script = make_script()
        entry: dict = {}
        runs = [
            ("on", AssistanceConfig(enabled=AssistanceFlags.only(name))),
            ("off", AssistanceConfig(enabled=AssistanceFlags.none())),
        ]
        if name == "fixed_offset" and backend == "qp":  # soft by default; show hard too
            only = AssistanceFlags.only(name)
            runs.append(("on_hard", AssistanceConfig(enabled=only, fixed_offset_priority="hard")))
        for state, assistance in runs:
            commands = run_script(robot, script, assistance, backend, groove)
            entry[state] = {**metric(commands, script), **_health(commands)}
        if name == "seeking":
            on, off = entry["on"]["seeking_error_mean_mm"], entry["off"]["seeking_error_mean_mm"]
            entry["on_off_ratio"] = on / off
        entry["targets"] = {}
        for target in TARGETS[name]:
            for state in ("on", "on_hard"):
                if state not in entry:
                    continue
                value = float(entry.get(target.metric, entry[state].get(target.metric)))
                key = target.metric if state == "on" else f"{target.metric} (hard)"
                entry["targets"][key] = {
                    "limit": target.limit,
                    "unit": target.unit,
                    "value": value,
                    "met": bool(target.met(value)),
                }
        results[name] = entry
    label = "qp" if backend == "qp" else (groove or GrooveConfig()).label
    meta = {"robot": robot.name, "seed": seed, "dt_s": DT, "simulated_operator": True,
            "backend": label}  # fmt: skip
    return {**results, "meta": meta}


def _experiments(results: dict) -> dict[str, dict]:
    return {name: entry for name, entry in results.items() if name != "meta"}


def targets_met(results: dict) -> bool:
    """True when every experiment that ran met all its targets."""
    return all(t["met"] for e in _experiments(results).values() for t in e["targets"].values())


def format_table(results: dict) -> str:
    """Plain-text table of :func:`run_modes` output."""
    meta = results["meta"]
    lines = [
        f"assistance modes ON vs OFF: robot {meta['robot']}, simulated operator, "
        f"seed {meta['seed']}",
        f"{'mode':<14} {'metric':<42} {'ON':>10} {'OFF':>10}  target",
    ]
    for name, entry in _experiments(results).items():
        rows = [(m, entry["on"][m], entry["off"][m]) for m in entry["on"] if m not in HEALTH_KEYS]
        if "on_off_ratio" in entry:
            rows.append(("on_off_ratio", entry["on_off_ratio"], math.nan))
        if "on_hard" in entry:
            rows += [
                (f"{m} (hard)", entry["on_hard"][m], math.nan)
                for m in entry["on_hard"]
                if m not in HEALTH_KEYS
            ]
        for metric, on, off in rows:
            target = entry["targets"].get(metric)
            mark = ""
            if target is not None:
                verdict = "ok" if target["met"] else "MISSED"
                unit = f" {target['unit']}" if target["unit"] else ""
                mark = f"<= {target['limit']:g}{unit}: {verdict}"
            off_text = "" if math.isnan(off) else f"{off:10.3f}"
            lines.append(f"{name:<14} {metric:<42} {on:>10.3f} {off_text:>10}  {mark}")
        states = [s for s in ("on", "on_hard", "off") if s in entry]
        health = ", ".join(
            f"{k} " + "/".join(str(entry[s][k]) for s in states) for k in HEALTH_KEYS
        )
        lines.append(f"{'':<14} {'/'.join(states).upper()} {health}")
    return "\n".join(lines)
