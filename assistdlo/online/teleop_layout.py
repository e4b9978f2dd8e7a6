"""The Foxglove layout for driving a session (``data/foxglove/teleop-layout.json``), built with foxglove-sdk.

:func:`teleop_layout` builds it with ``foxglove.layouts``; the shipped JSON is
its output (``python -m assistdlo.online.teleop_layout data/foxglove/teleop-layout.json``
rewrites it, a test checks that they agree). Panels: a 3D view in ``world``
whose publish tool sends a ``PointStamped`` (click = "move the hand above this
point"), the main camera, a Teleop panel on ``teleop.cmd_vel_topic``
(up/down = hand +x/-x, left/right = hand +y/-y at ``LAYOUT_SPEED_M_PER_S``,
published at ``LAYOUT_PUBLISH_RATE_HZ`` so the hand moves smoothly; a stop on
release), the Parameters panel (mode and the live tunables), one button per
trial service and the teleop status.
"""

from __future__ import annotations

import sys
from pathlib import Path

from assistdlo.online.params import TeleopParams
from assistdlo.online.teleop_actions import ACTIONS

__all__ = ["LAYOUT_PUBLISH_RATE_HZ", "LAYOUT_SPEED_M_PER_S", "teleop_layout", "write_layout"]

#: the Teleop panel's publish rate: above 1 / teleop.twist_timeout_s (4 Hz) so a held button never stutters
LAYOUT_PUBLISH_RATE_HZ = 20.0
#: the Teleop panel buttons' speed, m/s (times teleop.speed_scale; v_max bounds it)
LAYOUT_SPEED_M_PER_S = 0.05
#: the 3D panel publish tool's topic (PointStamped)
GOAL_TOPIC = "/teleop/goal"
_COLOURS = {"mark_success": "#2e7d32", "mark_failure": "#c62828", "emergency_stop": "#b71c1c"}


def teleop_layout(cmd_vel_topic: str) -> object:
    """A ``foxglove.layouts.Layout`` for ``assistdlo online --input foxglove``.

    ``cmd_vel_topic``: the Teleop panel's Twist topic (``teleop.cmd_vel_topic``).
    """
    import foxglove.layouts as fl

    v = LAYOUT_SPEED_M_PER_S
    teleop = fl.TeleopPanel(title="Drive the hand (world frame)", config=fl.TeleopConfig(
        topic=cmd_vel_topic, publish_rate=LAYOUT_PUBLISH_RATE_HZ,
        up_button=fl.TeleopButton(field="linear-x", value=v),
        down_button=fl.TeleopButton(field="linear-x", value=-v),
        left_button=fl.TeleopButton(field="linear-y", value=v),
        right_button=fl.TeleopButton(field="linear-y", value=-v),
        stop_button=fl.TeleopButton(field="linear-x", value=0.0),
        auto_send_stop_on_release=True))
    three_d = fl.ThreeDeePanel(title="Workcell (click: hand above the point)", config=fl.ThreeDeeConfig(
        follow_tf="world", fixed_frame="world",
        publish=fl.ThreeDeePublishSettings(type="point", point_topic=GOAL_TOPIC)))
    image = fl.ImagePanel(config=fl.ImageConfig(image_mode=fl.ImageModeConfig(image_topic="/main_camera/image")))
    buttons = [fl.SplitItem(content=fl.ServiceCallPanel(title=name, config=fl.ServiceCallConfig(
        service_name=name, request_payload="{}", button_text=name.replace("_", " "),
        button_tooltip=ACTIONS[name], button_color=_COLOURS.get(name), editing_mode=False)))
        for name in ACTIONS]
    status = fl.RawMessagesPanel(config=fl.RawMessagesConfig(topic_path="/teleop/status"))
    right = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=2, content=teleop),
        fl.SplitItem(proportion=3, content=fl.ParametersPanel()),
        fl.SplitItem(proportion=3, content=fl.SplitContainer(direction="column", items=buttons)),
        fl.SplitItem(proportion=2, content=status)])
    left = fl.SplitContainer(direction="column", items=[fl.SplitItem(proportion=3, content=three_d),
                                                        fl.SplitItem(proportion=2, content=image)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=left), fl.SplitItem(proportion=2, content=right)]))


def write_layout(path: str | Path, cmd_vel_topic: str | None = None) -> Path:
    """Write the layout JSON (indented, sorted keys) to ``path`` atomically.

    ``cmd_vel_topic`` defaults to ``teleop.cmd_vel_topic``'s default (the shipped layout).
    """
    import json

    from assistdlo.files import atomic_write_text

    topic = TeleopParams().cmd_vel_topic if cmd_vel_topic is None else cmd_vel_topic
    text = json.dumps(json.loads(teleop_layout(topic).to_json()), indent=1, sort_keys=True)
    path = Path(path)
    atomic_write_text(path, text + "\n")
    return path


if __name__ == "__main__":  # pragma: no cover - a maintenance entry point
    write_layout(sys.argv[1] if len(sys.argv) > 1 else "data/foxglove/teleop-layout.json")
