"""The 3D viewer explains why the slave does not follow and highlights the joint."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from telesar.arms.rotation import mat_to_quat
from telesar.viz.explain_view import LIMIT_COLOR, NOTHING

if TYPE_CHECKING:
    from conftest import Twin


def test_joint_at_its_stop_is_listed_and_highlighted(make_twin: Callable[[str], Twin]) -> None:
    twin = make_twin("telesar")
    s, view = twin.session, twin.viewer.insight.explain
    s.step(4000)
    view.update(s.snapshot(), force=True)
    assert view.text.content == NOTHING and view.highlighted == {}
    R = pin.exp3(np.array([0.0, 1.4, 0.0])) @ s.operator.goal_R
    s.set_operator_goal(s.operator.goal_p, mat_to_quat(R), s.operator.swivel)
    s.step(3000)
    view.update(s.snapshot(), force=True)
    assert "slave J6 is at its lower limit" in view.text.content
    assert view.highlighted.get(("slave", "J6")) == LIMIT_COLOR
    handles = view._links[("slave", "J6")]
    assert handles and all(tuple(h.color) == LIMIT_COLOR for h in handles)
    # Back to the neutral wrist: the tint goes, the link gets its own colour back.
    s.set_operator_goal(
        s.operator.goal_p, mat_to_quat(pin.exp3(np.array([0.0, -1.4, 0.0])) @ R), s.operator.swivel
    )
    s.step(3000)
    view.update(s.snapshot(), force=True)
    assert ("slave", "J6") not in view.highlighted
    assert all(tuple(h.color) == view._colors[id(h)] for h in handles)


def test_pacing_figures_are_explained(make_twin: Callable[[str], Twin]) -> None:
    text = make_twin("dual_master").viewer.insight.pacing_help.content
    for word in ("RTF", "overruns", "slipped ticks", "lateness p99", "Worry"):
        assert word in text
