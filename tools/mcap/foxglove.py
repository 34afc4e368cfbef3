"""The Foxglove view of a recording: `foxglove.SceneUpdate` messages drawing each robot as a box of the
scenario's body, its id as a label (Foxglove's JSON Schema, shipped as tools/schemas/foxglove.SceneUpdate.json)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from importlib import resources
from typing import Any

from agents.wire import WorldState
from world.scenario import BodyParams

SCENE_SCHEMA_NAME = "foxglove.SceneUpdate"
BODY_METADATA = "body"
"""The metadata entry with the body's footprint, JSON `{"length": L, "width": W}` (m)."""
BOX_HEIGHT = 0.25
"""Height of a robot's box in the scene (m); the scenario has no height."""


def body_metadata(body: BodyParams) -> str:
    """The value of the BODY_METADATA entry for `body`."""
    return json.dumps({"length": body.length, "width": body.width}, separators=(",", ":"))


def robot_box(metadata: Mapping[str, str]) -> tuple[float, float, float]:
    """The box (length, width, height) the scene draws: the body the recording's metadata names, else the
    default body (a Pioneer's footprint), for a recorder that was not told the scenario."""
    default = BodyParams()
    try:
        body = json.loads(metadata.get(BODY_METADATA) or "{}")
        length, width = float(body.get("length", default.length)), float(body.get("width", default.width))
    except (ValueError, TypeError, AttributeError):
        length, width = default.length, default.width
    if not (math.isfinite(length) and math.isfinite(width) and length > 0 and width > 0):
        length, width = default.length, default.width
    return length, width, BOX_HEIGHT


def foxglove_scene_schema() -> bytes:
    """Foxglove's JSON Schema of foxglove.SceneUpdate, byte for byte as shipped in tools/schemas."""
    return (resources.files("tools") / "schemas" / "foxglove.SceneUpdate.json").read_bytes()


def _time(ns: int) -> dict[str, int]:
    ns = max(int(ns), 0)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def _pose(x: float, y: float, z: float, heading: float) -> dict[str, Any]:
    half = heading / 2.0
    return {
        "position": {"x": x, "y": y, "z": z},
        "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)},
    }


def scene_update(state: WorldState, stamp_ns: int, box: tuple[float, float, float] | None = None) -> bytes:
    """A foxglove.SceneUpdate (JSON) showing `state`: one entity per robot, a `box` (length, width, height; by
    default the default body's) and its id as a label."""
    length, width, height = box if box is not None else robot_box({})
    stamp = _time(stamp_ns)
    entities = []
    for robot in sorted(state.robots, key=lambda r: r.id):
        color = _color(0.16, 0.47, 0.85) if robot.active else _color(0.55, 0.55, 0.55)
        entities.append(
            {
                "timestamp": stamp,
                "frame_id": "world",
                "id": f"robot/{robot.id}",
                "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": False,
                "metadata": [{"key": "active", "value": "true" if robot.active else "false"}],
                "arrows": [],
                "cubes": [
                    {
                        "pose": _pose(robot.x, robot.y, height / 2, robot.heading),
                        "size": {"x": length, "y": width, "z": height},
                        "color": color,
                    }
                ],
                "spheres": [],
                "cylinders": [],
                "lines": [],
                "triangles": [],
                "texts": [
                    {
                        "pose": _pose(robot.x, robot.y, height + 0.15, 0.0),
                        "billboard": True,
                        "font_size": 14.0,
                        "scale_invariant": True,
                        "color": _color(1.0, 1.0, 1.0),
                        "text": str(robot.id),
                    }
                ],
                "models": [],
            }
        )
    return json.dumps({"deletions": [], "entities": entities}, separators=(",", ":")).encode()
