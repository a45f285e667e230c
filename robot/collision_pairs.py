"""Self-collision pair lists: which pairs of links a robot record should check.

:func:`candidate_pairs` applies these rules to a loaded robot (locked joints are already
fixed there, so whatever they carry is part of their parent body):

1. only links that carry collision geometry take part;
2. links rigidly attached to each other (through fixed or locked joints) form one
   *body*; pairs within a body are dropped;
3. pairs of bodies at most ``min_joint_separation`` joints apart in the kinematic tree
   are dropped (1 = adjacent: parent and child through one joint; the default 2 also
   drops e.g. a link and its grandchild, which a joint pair between them keeps from
   colliding, and the two first shoulder links of a humanoid);
4. pairs closer than ``clearance`` at the ready posture are dropped: they touch by
   design (e.g. a hand and its own forearm around a spherical wrist) and would block
   the robot from its own ready posture;
5. optionally (``samples > 0``), pairs that never come closer than ``reach`` over
   random postures within the joint limits are dropped as geometrically impossible;
6. optionally, ``links`` restricts the candidates to pairs whose links both match one of
   the given names or regular expressions (e.g. the distal arm links and the torso), and
   ``between`` to pairs with one link matching each side of one of the given
   ``(pattern_a, pattern_b)`` (e.g. ``("torso", "left_(forearm|hand)")``); ``exclude``
   (same form) drops pairs by hand, e.g. pairs shown geometrically unable to come within
   the trigger distance (say why in the record).

Run ``python -m qp_bimanual.robot.collision_pairs ROBOT`` to print the TOML
``pairs = [...]`` of a robot (``--help`` for the options); the printed header records
the command line, so that a record's list can be regenerated.
"""

from __future__ import annotations

import argparse
import math
import re
import shlex
import sys
from collections.abc import Iterable, Sequence

import numpy as np

from qp_bimanual.robot.loader import LoadedRobot, load_robot


def link_bodies(robot: LoadedRobot) -> dict[str, int]:
    """Collision link → index of the pinocchio joint that moves it (its rigid body)."""
    model = robot.wrapper.model
    return {
        model.frames[g.parentFrame].name: int(g.parentJoint)
        for g in robot.wrapper.collision_model.geometryObjects
    }


def joint_separation(robot: LoadedRobot, joint_a: int, joint_b: int) -> int:
    """Number of joints on the tree path between the bodies of two pinocchio joints."""
    parents = robot.wrapper.model.parents

    def ancestors(j: int) -> list[int]:
        out = [j]
        while j != 0:
            j = int(parents[j])
            out.append(j)
        return out

    up_a, up_b = ancestors(joint_a), ancestors(joint_b)
    common = next(j for j in up_a if j in set(up_b))
    return up_a.index(common) + up_b.index(common)


def _geometry_indices(robot: LoadedRobot) -> dict[str, list[int]]:
    model = robot.wrapper.model
    out: dict[str, list[int]] = {}
    for k, g in enumerate(robot.wrapper.collision_model.geometryObjects):
        out.setdefault(model.frames[g.parentFrame].name, []).append(k)
    return out


class PairDistances:
    """Evaluates link-pair distances for arbitrary pairs (not only the installed ones).

    Works on a copy of the robot's collision model (so the robot's own pair list is left
    alone); the distance of a link pair is the minimum over their geometry pairs.
    """

    def __init__(self, robot: LoadedRobot, pairs: Sequence[tuple[str, str]]) -> None:
        import pinocchio as pin

        self._pin = pin
        self.robot = robot
        self.pairs = list(pairs)
        self.model = robot.wrapper.model
        self.data = self.model.createData()
        self.geom_model = robot.wrapper.collision_model.copy()
        self.geom_model.removeAllCollisionPairs()
        geoms = _geometry_indices(robot)
        self._owner: list[int] = []  # geometry pair k belongs to link pair _owner[k]
        for i, (a, b) in enumerate(self.pairs):
            for ga in geoms[a]:
                for gb in geoms[b]:
                    self.geom_model.addCollisionPair(pin.CollisionPair(ga, gb))
                    self._owner.append(i)
        self.geom_data = self._pin.GeometryData(self.geom_model)

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """Distances [m] of ``pairs`` at controlled joint positions ``q`` (``joint_names``)."""
        full = np.array(self.robot.wrapper.state.q, dtype=float)
        full[self.robot.q_index] = q
        self._pin.computeDistances(self.model, self.data, self.geom_model, self.geom_data, full)
        out = np.full(len(self.pairs), math.inf)
        for k, owner in enumerate(self._owner):
            out[owner] = min(out[owner], self.geom_data.distanceResults[k].min_distance)
        return out


def _matches(name: str, patterns: Sequence[re.Pattern[str]]) -> bool:
    return any(p.fullmatch(name) for p in patterns)


def _pair_patterns(specs: Iterable[tuple[str, str]]) -> list[tuple[re.Pattern[str], ...]]:
    return [(re.compile(pa), re.compile(pb)) for pa, pb in specs]


def _pair_matches(a: str, b: str, patterns: Sequence[tuple[re.Pattern[str], ...]]) -> bool:
    return any(
        (pa.fullmatch(a) and pb.fullmatch(b)) or (pa.fullmatch(b) and pb.fullmatch(a))
        for pa, pb in patterns
    )


def candidate_pairs(
    robot: LoadedRobot,
    *,
    min_joint_separation: int = 2,
    clearance: float | None = None,
    links: Iterable[str] | None = None,
    between: Iterable[tuple[str, str]] | None = None,
    exclude: Iterable[tuple[str, str]] | None = None,
    samples: int = 0,
    reach: float | None = None,
    seed: int = 0,
) -> list[tuple[str, str]]:
    """Self-collision pairs of ``robot`` filtered by the rules of the module docstring.

    Args:
        robot: a loaded robot; its ready posture is used for rule 4.
        min_joint_separation: drop pairs of bodies at most this many joints apart.
        clearance: [m] drop pairs closer than this at the ready posture (default: the
            record's ``self_collision.trigger``).
        links: names or regular expressions (full match); when given, both links of a
            pair must match one.
        between: ``(pattern_a, pattern_b)`` regular expressions (full match); when given,
            a pair is kept only if its links match both sides of one of them.
        exclude: ``(pattern_a, pattern_b)`` regular expressions; pairs matching one of
            them (either way round) are dropped.
        samples: number of random postures (uniform in the joint limits) for rule 5;
            0 disables it.
        reach: [m] rule 5 threshold (default: ``clearance``).
        seed: random seed of rule 5 (the result is deterministic for a given seed).

    Returns:
        Pairs of link names, each pair and the list ordered by the links' order in the
        model (deterministic).
    """
    sc = robot.description.self_collision
    clearance = sc.trigger if clearance is None else float(clearance)
    reach = clearance if reach is None else float(reach)
    bodies = link_bodies(robot)
    order = {name: i for i, name in enumerate(bodies)}
    names = list(bodies)
    if links is not None:
        patterns = [re.compile(p) for p in links]
        names = [n for n in names if _matches(n, patterns)]

    keep = None if between is None else _pair_patterns(between)
    drop = [] if exclude is None else _pair_patterns(exclude)

    def wanted(a: str, b: str) -> bool:
        if keep is not None and not _pair_matches(a, b, keep):
            return False
        return not _pair_matches(a, b, drop)

    pairs: list[tuple[str, str]] = []
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            ja, jb = bodies[a], bodies[b]
            if ja == jb or joint_separation(robot, ja, jb) <= min_joint_separation:
                continue
            if not wanted(a, b):
                continue
            pairs.append((a, b) if order[a] < order[b] else (b, a))
    if not pairs:
        return []

    distances = PairDistances(robot, pairs)
    at_ready = distances(robot.q_ready)
    pairs = [p for p, d in zip(pairs, at_ready, strict=True) if d >= clearance]

    if samples > 0 and pairs:
        distances = PairDistances(robot, pairs)
        rng = np.random.default_rng(seed)
        closest = np.full(len(pairs), math.inf)
        for _ in range(samples):
            q = rng.uniform(robot.q_lower, robot.q_upper)
            closest = np.minimum(closest, distances(q))
        pairs = [p for p, d in zip(pairs, closest, strict=True) if d < reach]
    return sorted(pairs, key=lambda p: (order[p[0]], order[p[1]]))


def pairs_toml(pairs: Sequence[tuple[str, str]], header: str = "") -> str:
    """TOML text ``pairs = [...]`` (one pair a line), preceded by ``header`` comment lines."""
    lines = [f"# {h}" for h in header.splitlines() if h]
    lines.append("pairs = [")
    lines += [f'    ["{a}", "{b}"],' for a, b in pairs]
    lines.append("]")
    return "\n".join(lines) + "\n"


COMMAND = "python -m qp_bimanual.robot.collision_pairs"


def build_parser() -> argparse.ArgumentParser:
    """The command-line parser of ``python -m qp_bimanual.robot.collision_pairs``."""
    parser = argparse.ArgumentParser(
        prog=COMMAND,
        description="Print the filtered self-collision pair list of a robot as TOML.",
    )
    parser.add_argument("robot", help="bundled robot name or path of a .toml record")
    parser.add_argument("--min-joint-separation", type=int, default=2, metavar="N")
    parser.add_argument(
        "--clearance",
        type=float,
        default=None,
        metavar="M",
        help="drop pairs closer than M metres at the ready posture (default: the record's trigger)",
    )
    parser.add_argument(
        "--links",
        nargs="+",
        default=None,
        metavar="REGEX",
        help="keep only pairs whose two links match one of these",
    )
    parser.add_argument(
        "--between",
        nargs=2,
        action="append",
        default=None,
        metavar=("REGEX_A", "REGEX_B"),
        help="keep only pairs with one link matching each; repeatable",
    )
    parser.add_argument(
        "--exclude",
        nargs=2,
        action="append",
        default=None,
        metavar=("REGEX_A", "REGEX_B"),
        help="drop pairs with one link matching each; repeatable",
    )
    parser.add_argument(
        "--samples",
        type=int,
        default=0,
        metavar="N",
        help="random postures for the 'never close' filter (0: off)",
    )
    parser.add_argument(
        "--reach",
        type=float,
        default=None,
        metavar="M",
        help="with --samples: drop pairs never closer than M metres",
    )
    parser.add_argument("--seed", type=int, default=0)
    return parser


def options(args: argparse.Namespace) -> dict:
    """Keyword arguments of :func:`candidate_pairs` from parsed command-line arguments."""
    return {
        "min_joint_separation": args.min_joint_separation,
        "clearance": args.clearance,
        "links": args.links,
        "between": args.between,
        "exclude": args.exclude,
        "samples": args.samples,
        "reach": args.reach,
        "seed": args.seed,
    }


def recorded_command(record_text: str) -> list[str] | None:
    """The arguments of the ``# Generated by: python -m ...`` line of a record, if any."""
    prefix = f"# Generated by: {COMMAND} "
    for line in record_text.splitlines():
        if line.startswith(prefix):
            return shlex.split(line[len(prefix) :])
    return None


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    robot = load_robot(args.robot)
    pairs = candidate_pairs(robot, **options(args))
    header = f"Generated by: {COMMAND} {shlex.join(argv)}\n{len(pairs)} pairs"
    sys.stdout.write(pairs_toml(pairs, header))
    return 0


if __name__ == "__main__":
    sys.exit(main())
