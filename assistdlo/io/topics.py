"""The topic map: which topics of a log carry which stream.

Defaults follow the realsense and tf conventions (see ``data/topics.toml``,
which spells them out and is kept equal to :func:`default_topic_map` by a
test). Override any subset from TOML::

    [cameras.left]
    color = "/cam_l/color/image_raw"

    [arms.right]
    human_pose = "/quest/right/pose"

Unknown tables or keys raise :class:`~assistdlo.errors.ConfigError` naming the
file, the key and the valid keys.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from assistdlo.errors import ConfigError, format_choices

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["ArmTopics", "CameraTopics", "TopicMap", "default_topic_map", "load_topic_map"]


@dataclass(frozen=True)
class CameraTopics:
    """Topics of one RGB-D camera (realsense layout) and its optical frame."""

    color: str
    depth: str
    info: str
    frame: str


@dataclass(frozen=True)
class ArmTopics:
    """Topics of one arm: human input, robot state, gripper, assistance command."""

    human_pose: str
    robot_pose: str
    gripper_cmd: str
    gripper_state: str
    command: str


def _camera(name: str) -> CameraTopics:
    return CameraTopics(
        color=f"/{name}_camera/color/image_raw",
        depth=f"/{name}_camera/aligned_depth_to_color/image_raw",
        info=f"/{name}_camera/color/camera_info",
        frame=f"{name}_camera_color_optical_frame",
    )


def _arm(name: str) -> ArmTopics:
    return ArmTopics(
        human_pose=f"/vr/{name}/pose",
        robot_pose=f"/franka_{name}/ee_pose",
        gripper_cmd=f"/vr/{name}/gripper",
        gripper_state=f"/franka_{name}/gripper_closed",
        command=f"/assistdlo/{name}/command",
    )


@dataclass(frozen=True)
class TopicMap:
    """All topics replay reads (and the recorder writes)."""

    cameras: dict[str, CameraTopics] = field(
        default_factory=lambda: {c: _camera(c) for c in ("left", "right", "main")})
    arms: dict[str, ArmTopics] = field(default_factory=lambda: {a: _arm(a) for a in ("left", "right")})
    tf: str = "/tf"
    tf_static: str = "/tf_static"
    mode: str = "/assistdlo/mode"
    events: str = "/trial/events"
    perception_done: str = "/assistdlo/perception_done"
    world_frame: str = "world"

    def all_topics(self) -> list[str]:
        """Every topic named by the map."""
        out = [self.tf, self.tf_static, self.mode, self.events, self.perception_done]
        for cam in self.cameras.values():
            out += [cam.color, cam.depth, cam.info]
        for arm in self.arms.values():
            out += [arm.human_pose, arm.robot_pose, arm.gripper_cmd, arm.gripper_state, arm.command]
        return out

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (the TOML layout)."""
        return dataclasses.asdict(self)


def default_topic_map() -> TopicMap:
    """The built-in defaults (equal to ``data/topics.toml``)."""
    return TopicMap()


def _table(origin: str, name: str, value: Any, cls: type, base: Any) -> Any:
    valid = [f.name for f in fields(cls)]
    if not isinstance(value, dict):
        raise ConfigError(f"{origin}: [{name}] must be a table, got {value!r}")
    for key, v in value.items():
        if key not in valid:
            raise ConfigError(f"{origin}: unknown key {key!r} in [{name}]; valid keys are "
                              f"{format_choices(valid)}")
        if not isinstance(v, str) or not v:
            raise ConfigError(f"{origin}: [{name}] {key} must be a non-empty string, got {v!r}")
    if base is None:
        missing = [k for k in valid if k not in value]
        if missing:
            raise ConfigError(f"{origin}: new [{name}] must give every key; missing "
                              f"{format_choices(missing)}")
        return cls(**value)
    return dataclasses.replace(base, **value)


def load_topic_map(path: str | Path | None = None,
                   overrides: dict[str, Any] | None = None) -> TopicMap:
    """Defaults, then a TOML file, then ``overrides`` (same layout).

    Raises
    ------
    ConfigError
        Missing or invalid TOML file, unknown keys, non-string topics.
    """
    tm = default_topic_map()
    sources: list[tuple[str, dict[str, Any]]] = []
    if path is not None:
        p = Path(path)
        try:
            sources.append((str(p), tomllib.loads(p.read_text(encoding="utf-8"))))
        except FileNotFoundError as err:
            raise ConfigError(f"topic map {str(p)!r} does not exist") from err
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"topic map {str(p)!r} is not valid TOML: {err}") from err
    if overrides:
        sources.append(("overrides", overrides))
    scalar = [f.name for f in fields(TopicMap) if f.name not in ("cameras", "arms")]
    for origin, data in sources:
        changes: dict[str, Any] = {}
        for key, value in data.items():
            if key in ("cameras", "arms"):
                cls = CameraTopics if key == "cameras" else ArmTopics
                if not isinstance(value, dict):
                    raise ConfigError(f"{origin}: [{key}] must be a table, got {value!r}")
                current = dict(getattr(tm, key))
                for name, table in value.items():
                    current[name] = _table(origin, f"{key}.{name}", table, cls, current.get(name))
                changes[key] = current
            elif key in scalar:
                if not isinstance(value, str) or not value:
                    raise ConfigError(f"{origin}: {key} must be a non-empty string, got {value!r}")
                changes[key] = value
            else:
                raise ConfigError(f"{origin}: unknown key {key!r}; valid keys are "
                                  f"{format_choices(['cameras', 'arms', *scalar])}")
        tm = dataclasses.replace(tm, **changes)
    return tm
