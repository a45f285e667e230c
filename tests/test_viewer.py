"""The viewer shows the assistance state: the active mode's plate, the fixed-offset
proxy frame while that mode is blended in, the arbitrated handover goals while the NLP
runs; the HTML replay is written (a real meshcat server, no browser)."""

from __future__ import annotations

import numpy as np
import pytest

from qp_bimanual.controller import SharedController
from qp_bimanual.robot import load_robot
from tests.conftest import REST_HANDS, hand_frame

pytest.importorskip("meshcat")


def test_mode_plate_proxy_and_handover_goals_follow_the_policy(tmp_path) -> None:
    from qp_bimanual.viewer import MODE_STYLE, MeshcatViewer

    robot = load_robot("qpb-torso")
    controller = SharedController(robot)
    viewer = MeshcatViewer(robot, live_rate_hz=1000.0, record_path=tmp_path / "run.html")
    seen = []
    try:
        for k, action in enumerate(["null"] * 5 + ["fixed_offset"] * 40 + ["self_handover"] * 40):
            # for the handover the hands come together (0.2 m/s each), which also lets go
            # of the carry (an engaged carry is kept while the hands do not part)
            approach = 0.2 * 0.01 * max(0, k - 45)
            hands = REST_HANDS + np.array([[0.0, -approach, 0.0], [0.0, approach, 0.0]])
            command = controller.step(hand_frame(0.01 * k, hands), 0.01 * k, action)
            viewer.write(command)
            seen.append((viewer.shown_mode, dict(viewer.shown_overlays)))
            assert (command.T_world_proxy is not None) == viewer.shown_overlays["proxy"]
    finally:
        html = viewer.close()
    assert seen[0] == (None, {"proxy": False, "handover": False})
    assert seen[44] == ("fixed_offset", {"proxy": True, "handover": False})
    assert seen[-1] == ("self_handover", {"proxy": False, "handover": True})
    assert set(MODE_STYLE) >= {None, "fixed_offset", "self_handover"}
    assert html is not None and html.stat().st_size > 100_000  # the scene and its animation
