"""meshcat live view of a run: the robot, the end-effector goals, the operator's
(mapped) hands, the active assistance mode (a coloured label above the robot), the
fixed-offset object proxy frame and the arbitrated self-handover goals; optionally a
self-contained HTML replay (meshcat animation).

meshcat starts its own server (zmq + web, on localhost) and needs no display: the URL it
prints can be opened from any browser that can reach the machine.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from qp_bimanual.command import Command
from qp_bimanual.deps import require
from qp_bimanual.hands import SIDES
from qp_bimanual.robot.loader import LoadedRobot

if TYPE_CHECKING:
    from qp_bimanual.scenarios.world import Box

GOAL_TRIAD_LENGTH = 0.08  # [m]
HAND_BOX_SIZE = (0.09, 0.03, 0.09)  # [m] a flat hand-sized box (x, y, z)
HAND_COLOR = {"left": 0x3B7DD8, "right": 0xD83B3B}
# Camera eye in the robot world (m): front right, above the shoulders; meshcat's orbit
# controls keep looking at the world origin (the robot's feet).
CAMERA_EYE = (2.2, -1.3, 1.9)
# The active mode: label and colour of the plate shown above the robot (None: mimicry).
MODE_STYLE: dict[str | None, tuple[str, str]] = {
    None: ("mimicry", "#6b6b6b"),
    "fixed_offset": ("fixed offset", "#c2185b"),  # not the default robot's orange
    "hold_left": ("left hand fixed", "#2f6fbf"),
    "hold_right": ("right hand fixed", "#2f6fbf"),
    "self_handover": ("self-handover", "#2e9e4a"),
    "seek_left": ("left hand seeking", "#8a3fbf"),
    "seek_right": ("right hand seeking", "#8a3fbf"),
}
MODE_PLATE_SIZE = (0.002, 0.12, 0.6)  # [m] thin plate (box x, y, z before the turn below)
MODE_PLATE_HEIGHT = 1.85  # [m] above the robot's feet
PROXY_TRIAD_LENGTH = 0.15  # [m]
HANDOVER_GOAL_RADIUS = 0.025  # [m]
HANDOVER_GOAL_COLOR = 0x2E9E4A


def _label_png(text: str, color: str) -> bytes:
    """A PNG of ``text`` in white on ``color`` (matplotlib; meshcat has no text)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    fig = plt.figure(figsize=(5.0, 1.0), dpi=100)
    fig.patch.set_facecolor(color)
    fig.text(0.5, 0.5, text, color="white", fontsize=34, ha="center", va="center")
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", facecolor=color)
    plt.close(fig)
    return buffer.getvalue()


@dataclass(frozen=True)
class _Frame:
    """What one frame of the HTML replay shows."""

    q: np.ndarray
    T_goal: np.ndarray
    T_hand: np.ndarray
    mode: str | None
    T_proxy: np.ndarray | None
    handover: bool
    objects: dict[str, np.ndarray]  # scenario box name -> pose


def _translation(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


_AWAY = _translation(0.0, 0.0, -100.0)  # where the HTML replay parks hidden objects [m]
# three.js maps an image on a box's +x face with u along −z and v along +y: turning the
# plate +90° about x puts the text's baseline along world +y (left to right as seen from
# the front) and its up along world +z.
_PLATE_POSE = _translation(0.0, 0.0, MODE_PLATE_HEIGHT)
_PLATE_POSE[:3, :3] = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]


def _triad(meshcat_geometry, length: float):
    """Three coloured axes (x red, y green, z blue) as one line-segments object."""
    points = np.array(
        [[0, 0, 0], [length, 0, 0], [0, 0, 0], [0, length, 0], [0, 0, 0], [0, 0, length]],
        dtype=np.float32,
    ).T
    colors = np.array(
        [[1, 0, 0], [1, 0.6, 0], [0, 1, 0], [0.6, 1, 0], [0, 0, 1], [0, 0.6, 1]], dtype=np.float32
    ).T
    return meshcat_geometry.LineSegments(
        meshcat_geometry.PointsGeometry(position=points, color=colors),
        meshcat_geometry.LineBasicMaterial(vertexColors=True, linewidth=3),
    )


class MeshcatViewer:
    """Shows commands in meshcat; use as a command sink (``write``) of a session.

    Args:
        robot: the loaded robot (its visual model is drawn).
        live_rate_hz: at most this many live updates per second of *scenario* time
            (meshcat messages cost milliseconds with mesh robots).
        record_path: if given, ``close()`` writes a self-contained HTML replay there,
            sampled at ``record_fps`` frames per second of scenario time.
        zmq_url: connect to an already running meshcat server instead of starting one.
    """

    def __init__(
        self,
        robot: LoadedRobot,
        *,
        live_rate_hz: float = 30.0,
        record_path: str | Path | None = None,
        record_fps: float = 25.0,
        zmq_url: str | None = None,
    ) -> None:
        meshcat = require("meshcat", "the meshcat viewer")
        require("pinocchio", "the meshcat viewer")
        from meshcat import geometry as g
        from pinocchio.visualize import MeshcatVisualizer

        self.robot = robot
        self.vis = meshcat.Visualizer(zmq_url=zmq_url) if zmq_url else meshcat.Visualizer()
        self.vis.delete()
        w = robot.wrapper
        self.viz = MeshcatVisualizer(w.model, w.collision_model, w.visual_model)
        self.viz.initViewer(viewer=self.vis)
        self.viz.loadViewerModel("robot")
        self._q_full = np.array(w.state.q)
        for side in SIDES:
            self.vis["goals"][side.label].set_object(_triad(g, GOAL_TRIAD_LENGTH))
            self.vis["hands"][side.label].set_object(
                g.Box(HAND_BOX_SIZE),
                g.MeshLambertMaterial(color=HAND_COLOR[side.label], opacity=0.45, transparent=True),
            )
        for mode, (text, color) in MODE_STYLE.items():
            texture = g.ImageTexture(image=g.PngImage(_label_png(text, color)))
            plate = self.vis["mode"][str(mode)]
            plate.set_object(g.Box(MODE_PLATE_SIZE), g.MeshBasicMaterial(map=texture))
            plate.set_transform(_PLATE_POSE)
            plate.set_property("visible", mode is None)
        self.vis["proxy"].set_object(_triad(g, PROXY_TRIAD_LENGTH))
        self.vis["proxy"].set_property("visible", False)
        for side in SIDES:
            self.vis["handover"][side.label].set_object(
                g.Sphere(HANDOVER_GOAL_RADIUS),
                g.MeshLambertMaterial(color=HANDOVER_GOAL_COLOR, opacity=0.6, transparent=True),
            )
            self.vis["handover"][side.label].set_property("visible", False)
        self.objects: list = []  # scenario boxes (qp_bimanual.scenarios.world.Box), drawn live
        self.shown_mode: str | None = None  # the mode plate now visible
        self.shown_overlays = {"proxy": False, "handover": False}
        self._set_camera()
        self._live_period = 1.0 / live_rate_hz
        self._last_live = -math.inf
        self.record_path = Path(record_path) if record_path else None
        self._record_period = 1.0 / record_fps
        self._record_fps = record_fps
        self._last_frame_t = -math.inf
        self._frames: list[_Frame] = []
        self.display_q(robot.get_q())

    def _set_camera(self) -> None:
        """Look at the robot from the front right (meshcat's camera frame is y-up)."""
        x, y, z = CAMERA_EYE
        self.vis["/Cameras/default/rotated/<object>"].set_property("position", [x, z, -y])

    @property
    def url(self) -> str:
        return self.vis.url()

    def _full_q(self, q: np.ndarray) -> np.ndarray:
        self._q_full[self.robot.q_index] = q
        return self._q_full

    def display_q(self, q: np.ndarray) -> None:
        """Draw the robot at controlled-joint positions ``q`` (rad)."""
        self.viz.display(self._full_q(q))

    def _show_poses(self, target, T_goal: np.ndarray, T_hand: np.ndarray | None) -> None:
        for side in SIDES:
            target["goals"][side.label].set_transform(T_goal[side])
            hand = target["hands"][side.label]
            if T_hand is not None and np.all(np.isfinite(T_hand[side])):
                hand.set_transform(T_hand[side])
                hand.set_property("visible", True)
            else:
                hand.set_property("visible", False)

    def show_objects(self, boxes: Sequence[Box]) -> None:
        """Draw a scenario's boxes; their poses are re-read at every update (the scenario
        moves them), so put the scenario before the viewer among the session's sinks."""
        from meshcat import geometry as g

        self.objects = list(boxes)
        for box in self.objects:
            material = g.MeshLambertMaterial(
                color=box.color, opacity=box.opacity, transparent=box.opacity < 1.0
            )
            self.vis["objects"][box.name].set_object(g.Box(box.size), material)
            self.vis["objects"][box.name].set_transform(box.T_world_box)

    def _show_assistance(self, command: Command) -> None:
        """Mode plate, proxy frame and handover goals; meshcat messages only on change."""
        mode = command.diagnostics.mode
        if mode not in MODE_STYLE:
            mode = None
        if mode != self.shown_mode:
            self.vis["mode"][str(self.shown_mode)].set_property("visible", False)
            self.vis["mode"][str(mode)].set_property("visible", True)
            self.shown_mode = mode
        proxy = command.T_world_proxy is not None
        if proxy:
            self.vis["proxy"].set_transform(command.T_world_proxy)
        handover = command.diagnostics.arbitration_ok is not None
        if handover:
            for side in SIDES:
                position = command.T_world_goal[side, :3, 3]
                self.vis["handover"][side.label].set_transform(_translation(*position))
        for name, shown in (("proxy", proxy), ("handover", handover)):
            if shown != self.shown_overlays[name]:
                self.vis[name].set_property("visible", shown)
                self.shown_overlays[name] = shown

    def write(self, command: Command) -> None:
        """Live update (rate-limited) and, when recording, keep an animation frame."""
        if command.t - self._last_live >= self._live_period - 1e-9:
            self._last_live = command.t
            self.display_q(command.q)
            self._show_poses(self.vis, command.T_world_goal, command.T_world_hand)
            self._show_assistance(command)
            for box in self.objects:
                self.vis["objects"][box.name].set_transform(box.T_world_box)
        if (
            self.record_path is not None
            and command.t - self._last_frame_t >= self._record_period - 1e-9
        ):
            self._last_frame_t = command.t
            hand = (
                command.T_world_hand
                if command.T_world_hand is not None
                else np.full((2, 4, 4), np.nan)
            )
            handover = command.diagnostics.arbitration_ok is not None
            self._frames.append(
                _Frame(
                    command.q.copy(),
                    command.T_world_goal.copy(),
                    hand.copy(),
                    command.diagnostics.mode if command.diagnostics.mode in MODE_STYLE else None,
                    None if command.T_world_proxy is None else command.T_world_proxy.copy(),
                    handover,
                    {box.name: box.T_world_box.copy() for box in self.objects},
                )
            )

    def save_html(self, path: str | Path) -> Path:
        """Write the recorded frames as a self-contained HTML meshcat animation."""
        from meshcat.animation import Animation

        anim = Animation(default_framerate=self._record_fps)
        live_viewer = self.viz.viewer
        try:
            for i, f in enumerate(self._frames):
                with anim.at_frame(self.vis, i) as frame:
                    # Reuse pinocchio's placement code, pointed at the animation frame.
                    self.viz.viewer = frame
                    self.viz.display(self._full_q(f.q))
                    for side in SIDES:
                        frame["goals"][side.label].set_transform(f.T_goal[side])
                        if np.all(np.isfinite(f.T_hand[side])):
                            frame["hands"][side.label].set_transform(f.T_hand[side])
                        goal = _translation(*f.T_goal[side, :3, 3]) if f.handover else _AWAY
                        frame["handover"][side.label].set_transform(goal)
                    # animation tracks carry poses only: hidden objects are moved away
                    for mode in MODE_STYLE:
                        pose = _PLATE_POSE if mode == f.mode else _AWAY
                        frame["mode"][str(mode)].set_transform(pose)
                    frame["proxy"].set_transform(_AWAY if f.T_proxy is None else f.T_proxy)
                    for name, T in f.objects.items():
                        frame["objects"][name].set_transform(T)
        finally:
            self.viz.viewer = live_viewer
        # The animation places these; their static pose is "away" as well, because a
        # track that never changes (a mode that never engaged) may be dropped by the
        # player, leaving the object where it was last put live.
        overlays = [self.vis["proxy"], *(self.vis["handover"][side.label] for side in SIDES)]
        overlays += [self.vis["mode"][str(mode)] for mode in MODE_STYLE]
        for node in overlays:
            node.set_transform(_AWAY)
            node.set_property("visible", True)
        self.vis.set_animation(anim, play=True, repetitions=1)
        time.sleep(0.2)  # let the server apply the animation before snapshotting
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.vis.static_html())
        return path

    def close(self) -> Path | None:
        """Write the HTML replay if one was requested; returns its path."""
        if self.record_path is not None and self._frames:
            return self.save_html(self.record_path)
        return None
