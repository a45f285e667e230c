"""Family A's task grammar: the building blocks of each action and the Markov chain
of task macros that sequences them into one operator's segment list.

Sequences. A small Markov chain over task *macros* chains the building blocks; its state is
which hand (if any) holds an object. With free hands: fetch an object (seek, bring back),
fetch and pass it (seek, self-handover), stack things (seek, place; repeated), carry a big
object (grasp, carry, release), hold a table object and work on it, idle, independent
motion. Holding: work on it with the other hand, fetch a tool with the other hand and work,
pass it over, put it down. Short idle pauses follow a macro now and then. The dominant hand
does most seeking and working (``dominant_bias``), and the chain is steered toward class
balance (``balance_strength``) so that every label is well represented within minutes.

Each sample is labelled (docs/classifier/labelling.md) with one of
:data:`qp_bimanual.actions.ACTION_LABELS`, and every class has the kinematic signature the
paper (section 2.1) found in people:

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
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial

import numpy as np
from scipy.spatial.transform import Rotation

from qp_bimanual.actions import ACTION_LABELS, NULL_LABEL
from qp_bimanual.hands import SIDES, Side
from qp_bimanual.operators.person import (
    OUTWARD,
    GeneratorConfig,
    OperatorStyle,
    Range,
    rest_pose,
    rest_rotations,
)
from qp_bimanual.operators.primitives import (
    STILL,
    HandPlan,
    HandsMotion,
    Motion,
    Oscillation,
    RigidMotion,
    Segment,
    Submovement,
    beta_peak,
)

_FIXED = "fixed_offset"
_HANDOVER = "self_handover"


def _fixed_label(side: Side) -> str:
    return f"{side.label}_hand_fixed"


def _seeking_label(side: Side) -> str:
    return f"{side.label}_hand_seeking"


class _Infeasible(Exception):
    """A sampled block would leave the workspace or bring the hands too close."""


_ATTEMPTS = 8
_CHECK_MARGIN = 0.015  # m: nominal motion keeps this far inside limits (room for noise)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


class TaskGrammar:
    """Builds the segment list for one operator from one random stream."""

    def __init__(self, style: OperatorStyle, config: GeneratorConfig, rng: np.random.Generator):
        self.s = style
        self.c = config
        self.rng = rng
        self.rest_pos = rest_pose(style)[0]
        self.rest_rot = rest_rotations(style)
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
        self.segments: list[Segment] = []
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
    ) -> Submovement:
        """A profiled move whose peak speed is ``peak_speed`` (m/s) for the translation and
        at most ``angular_speed`` (rad/s) for the rotation."""
        a, b = shape if shape is not None else self._shape()
        dr = np.zeros(3) if dr is None else np.asarray(dr, dtype=float)
        peak = beta_peak(a, b)
        duration = max(
            float(np.linalg.norm(dp)) * peak / peak_speed,
            float(np.linalg.norm(dr)) * peak / angular_speed,
            min_duration,
        )
        return Submovement(start, duration, np.asarray(dp, dtype=float), dr, a, b)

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
        motion: Motion,
        active: Side | None = None,
        check: Callable[[np.ndarray], bool] | None = None,
    ) -> Segment:
        seg = Segment(kind, label, self.t, duration, active, self.pos.copy(), self.quat, motion)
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
        self._emit("idle", NULL_LABEL, duration, HandsMotion((STILL, STILL)))

    def rest(self) -> None:
        """Both hands return (asynchronously) to the rest pose; wrists turn back."""
        plans = []
        for side in SIDES:
            target = self._clip(self.rest_pos[side] + self.rng.normal(0.0, 0.02, 3))
            dp = target - self.pos[side]
            v = self._speed(self.c.transition_peak_speed)
            dr = self._turn(side, self.rng.uniform(0.8, 1.0), self.rng.uniform(0.0, 0.1))
            plans.append(HandPlan((self._move(dp, v, self.rng.uniform(0.0, 0.3), dr),)))
        end = max(p.end for p in plans) + self._time(0.15)
        self._emit("rest", NULL_LABEL, end, HandsMotion(tuple(plans)))

    def independent(self) -> None:
        """Both hands move independently (uncorrelated targets, timing and wrist turns)."""
        duration = self._time(self._uniform(self.c.independent_duration))
        plans = []
        for side in SIDES:
            p = self.pos[side].copy()
            moves: list[Submovement] = []
            t0 = self.rng.uniform(0.0, 0.3 * duration)
            n_moves = int(self.rng.integers(1, 4))
            total_turn = self._turn(side, self.rng.uniform(0.3, 0.9), self.rng.uniform(0.1, 0.5))
            for _ in range(n_moves):
                reach = self.rng.uniform(0.08, 0.22) * self.s.amplitude_factor
                offset = _unit(self.rng.normal(0.0, 1.0, 3) * [1.0, 0.8, 1.0]) * reach
                offset[1] = OUTWARD[side] * abs(offset[1])  # stay on the own side
                target = self._clip(self.rest_pos[side] + offset)
                v = self._speed(self.c.transition_peak_speed)
                move = self._move(target - p, v, t0, total_turn / n_moves)
                moves.append(move)
                p = target
                t0 = move.start + move.duration * self.rng.uniform(0.6, 1.0)
            plans.append(HandPlan(tuple(moves)))
        end = max(duration, max(p.end for p in plans) + 0.1)
        self._emit("independent", NULL_LABEL, end, HandsMotion(tuple(plans)))

    def _work_point(self, side: Side) -> np.ndarray:
        """Where a hand holds an object in front of the body (near the midline)."""
        offset = [
            self.rng.uniform(0.02, 0.15),
            -OUTWARD[side] * self.rng.uniform(0.0, 0.1),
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
        plans = [STILL, STILL]
        plans[side] = HandPlan(moves)
        if self.rng.random() < 0.3:  # the other hand adjusts a little meanwhile
            dp = self._clip(self.rest_pos[other] + self.rng.normal(0, 0.02, 3)) - self.pos[other]
            start = self.rng.uniform(0.0, moves[0].duration)
            plans[other] = HandPlan((self._move(dp, 0.8 * v, start),))
        end = max(p.end for p in plans) + self._time(0.2)
        self._emit(kind, NULL_LABEL, end, HandsMotion(tuple(plans)), side)

    def put_down(self, side: Side) -> None:
        """``side`` puts its object down (out and a pause, then maybe back to rest), moderate
        speed (null)."""
        u = _unit(
            np.array(
                [
                    self.rng.uniform(0.0, 1.0),
                    OUTWARD[side] * self.rng.uniform(0.2, 1.0),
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
        plans = [STILL, STILL]
        plans[side] = HandPlan(tuple(moves))
        self._emit("put_down", NULL_LABEL, end, HandsMotion(tuple(plans)), side)

    def place(self, side: Side) -> None:
        """``side`` carries what it grasped to a stack in front (its own side of the
        midline) at moderate speed, turns the wrist back and lets go (null)."""
        target = self._clip(
            np.array(
                [
                    self.s.rest_forward + self.rng.uniform(0.08, 0.2),
                    OUTWARD[side] * self.rng.uniform(0.05, 0.12),
                    self.s.rest_height + self.rng.uniform(-0.02, 0.08),
                ]
            )
        )
        v = self._speed(self.c.transition_peak_speed)
        turn = self._turn(side, self.rng.uniform(0.6, 1.0), 0.05)
        move = self._move(target - self.pos[side], v, 0.0, turn, self._shape(-0.1))
        plans = [STILL, STILL]
        plans[side] = HandPlan((move,))
        end = move.end + self._time(self.rng.uniform(0.15, 0.35))
        self._emit("place", NULL_LABEL, end, HandsMotion(tuple(plans)), side)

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
                        OUTWARD[side] * self.rng.uniform(-0.1, 1.0),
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
        yaw = 0.6 * math.atan2(u[1], u[0]) - 0.6 * math.atan2(OUTWARD[side] * 0.3, 1.0)
        wrist = np.array([0.0, 0.0, yaw]) + self._axis((1.0, 0.6, 0.3)) * self._uniform(
            self.c.reach_wrist_turn
        )
        dp = target - p
        moves = [self._move(dp, v, 0.0, wrist, shape, angular_speed=6.0)]
        if self.rng.random() < 0.35:  # a small corrective submovement near the end
            fix = self._axis((1, 1, 1)) * self.rng.uniform(0.01, 0.03)
            main = self._move(dp - fix, v, 0.0, wrist, shape, angular_speed=6.0)
            corr = Submovement(0.75 * main.duration, self.rng.uniform(0.25, 0.35), fix, np.zeros(3))
            moves = [main, corr]
        plans = [STILL, STILL]
        plans[side] = HandPlan(tuple(moves))
        reach_end = max(m.end for m in moves)
        self._emit("seek", _seeking_label(side), reach_end, HandsMotion(tuple(plans)), side)
        # the grasp pause is not a reach (SPEC: the hand "reaches out fast"): null
        pause = self._time(self._uniform(self.c.grasp_pause))
        self._emit("grasp", NULL_LABEL, pause, HandsMotion((STILL, STILL)), side)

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
                        OUTWARD[worker] * self.rng.uniform(0.5, 1.0),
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
        plans = [STILL, STILL]
        plans[worker] = HandPlan((approach,))
        end = approach.end + self._time(0.2)
        self._emit("work_approach", NULL_LABEL, end, HandsMotion(tuple(plans)), worker)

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
        osc = Oscillation(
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
        plans = [STILL, STILL]
        plans[worker] = HandPlan((), osc)
        self._emit(f"work_{kind}", _fixed_label(held), duration, HandsMotion(tuple(plans)), held)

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
        plans = [STILL, STILL]
        plans[worker] = HandPlan(tuple(moves))
        self._emit("work_discrete", _fixed_label(held), t, HandsMotion(tuple(plans)), held)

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
        contact = np.stack([meet + 0.5 * contact_d * OUTWARD[side] * e for side in SIDES])
        va = self._speed(self.c.handover_approach_speed)
        shapes = [self._shape(0.5, lo=0.3) for _ in SIDES]
        duration = [0.0, 0.0]
        for side, v in ((giver, va), (receiver, 0.9 * va)):
            d = float(np.linalg.norm(contact[side] - start[side]))
            duration[side] = max(d * beta_peak(*shapes[side]) / v, 0.3)
        duration[receiver] = max(duration[receiver], duration[giver] * self.rng.uniform(0.8, 1.0))
        t_contact = max(duration)
        hold = self._time(self._uniform(self.c.handover_hold))
        shift = self._axis((1, 1, 1)) * self.rng.uniform(0.003, 0.012)  # object changes hands
        ratio = self._uniform(self.c.handover_separation_ratio)
        targets = [np.zeros(3), np.zeros(3)]
        targets[giver] = self._clip(self.rest_pos[giver] + self.rng.normal(0.0, 0.02, 3))
        targets[receiver] = self._work_point(receiver)
        targets[receiver][1] += OUTWARD[receiver] * self.rng.uniform(0.0, 0.08)
        plans = []
        for side in SIDES:
            lag = self.rng.uniform(0.0, 0.04) if side == receiver else 0.0
            wrist = self._axis((1.0, 0.6, 0.6)) * self.rng.uniform(0.1, 0.45)
            dp = contact[side] - start[side]
            begin = max(0.0, t_contact - duration[side] - lag)
            approach = Submovement(begin, duration[side], dp, wrist, *shapes[side])
            approach_speed = float(np.linalg.norm(dp)) * beta_peak(*shapes[side]) / duration[side]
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
            hold_move = Submovement(t_contact, max(hold, 0.05), shift, np.zeros(3))
            plans.append(HandPlan((approach, hold_move, sep)))
        end = max(p.end for p in plans) + self._time(0.1)
        self._emit("handover", _HANDOVER, end, HandsMotion(tuple(plans)), giver)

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
            grip = centre + 0.5 * width * OUTWARD[side] * y_hat
            via = grip + OUTWARD[side] * y_hat * self.rng.uniform(0.05, 0.1)
            via += [-self.rng.uniform(0.0, 0.05), 0.0, self.rng.uniform(0.0, 0.04)]
            grip_rot = (
                Rotation.from_rotvec([0.0, 0.0, yaw])
                * Rotation.from_rotvec(self._axis((1, 1, 1)) * self.rng.uniform(0.0, 0.12))
                * Rotation.from_rotvec([-OUTWARD[side] * math.pi / 2, 0.0, 0.0])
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
            plans.append(HandPlan((first, second)))
        end = max(p.end for p in plans) + self._time(self.rng.uniform(0.1, 0.3))
        self._emit("grasp", NULL_LABEL, end, HandsMotion(tuple(plans)))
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
        moves: list[Submovement] = []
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

        motion = RigidMotion(tuple(moves))
        self._emit("carry", _FIXED, end, motion, check=moved_enough)

    def release(self) -> None:
        """Both hands let go of the big object (outward) and return to rest (null)."""
        plans = []
        y_hat = _unit(self.pos[Side.LEFT] - self.pos[Side.RIGHT])
        for side in SIDES:
            out = y_hat * OUTWARD[side] * self.rng.uniform(0.05, 0.12)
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
            plans.append(HandPlan((first, second)))
        end = max(p.end for p in plans) + self._time(0.15)
        self._emit("release", NULL_LABEL, end, HandsMotion(tuple(plans)))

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

    def run(self, duration: float) -> list[Segment]:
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


__all__ = ["TaskGrammar"]
