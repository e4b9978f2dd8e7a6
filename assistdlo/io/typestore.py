"""ROS type stores shared by the readers and writers.

``rosbags`` ships a ROS 1 Noetic type store without ``tf2_msgs``; we register
``tf2_msgs/msg/TFMessage`` from its message definition so ``/tf`` can be
written and read (its md5 then matches real ``rosbag``'s).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

__all__ = ["msgdef", "normalise_msgtype", "ros_typestore"]

_TF_MSG = "geometry_msgs/TransformStamped[] transforms"


@lru_cache(maxsize=2)
def ros_typestore(ros_version: int = 1) -> Any:
    """The rosbags type store for ROS 1 (Noetic + tf2_msgs) or ROS 2 (Humble)."""
    if ros_version == 1:
        store = get_typestore(Stores.ROS1_NOETIC)
        if "tf2_msgs/msg/TFMessage" not in store.types:
            store.register(get_types_from_msg(_TF_MSG, "tf2_msgs/msg/TFMessage"))
        return store
    return get_typestore(Stores.ROS2_HUMBLE)


def normalise_msgtype(name: str) -> str:
    """``sensor_msgs/Image`` -> ``sensor_msgs/msg/Image``; other names unchanged."""
    parts = name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name


@lru_cache(maxsize=64)
def msgdef(msgtype: str, ros_version: int) -> tuple[str, str]:
    """(definition text, md5 or '') of ``msgtype`` in the ROS 1 or ROS 2 store."""
    store = ros_typestore(ros_version)
    text, digest = store.generate_msgdef(msgtype, ros_version=ros_version)
    return text, digest
