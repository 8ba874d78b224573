"""The public socket API (JSON; the request id in the envelope, the reply type ``<type>_reply``):
its requests, and which service answers each.

Why apart from the runtime messages (``protocol.messages``): this is the contract that scripts,
the CLI and the bench drive pcvr by, so it must change only on purpose; SPEC.md lists every
field. The classes register in the one registry of ``protocol.codec``.
"""
from __future__ import annotations

from dataclasses import field
from typing import ClassVar

from protocol.codec import message

# ---- public socket API (JSON; request id in the envelope, reply type <type>_reply) ----------

@message
class StatusRequest:
    TYPE: ClassVar[str] = "status"


@message
class ConfigGet:
    TYPE: ClassVar[str] = "config_get"
    key: str | None = None


@message
class ConfigSet:
    TYPE: ClassVar[str] = "config_set"
    values: dict


@message
class PoseSet:
    TYPE: ClassVar[str] = "pose_set"
    position: list                      # 3 float, scene units
    yaw: float = 0.0                    # degrees, 0 looks along +y, positive turns left
    pitch: float = 0.0                  # degrees, positive looks up


@message
class PathPlay:
    TYPE: ClassVar[str] = "path_play"
    path: str = "orbit"                 # built-in name (orbit, flyover) or a JSON/CSV file
    speed: float = 1.0
    loop: bool = True


@message
class StatsRequest:
    TYPE: ClassVar[str] = "stats"
    frames: int = 90
    past: bool = False                  # summarise the last N frames already seen instead of the next N


@message
class ScreenshotRequest:
    TYPE: ClassVar[str] = "screenshot"
    eye: str = "left"                   # left | right


@message
class InputRequest:
    TYPE: ClassVar[str] = "send_input"
    kind: str
    code: str
    value: list = field(default_factory=list)


@message
class ShutdownRequest:
    TYPE: ClassVar[str] = "shutdown"


# ---- measuring, cloud transforms, navigation (answered by interaction; paper section 3.4) ------

@message
class MeasurePick:
    TYPE: ClassVar[str] = "measure_pick"
    xyz: list                           # 3 float, world units of the cloud (frame world) or scene
    cloud: int | None = None            # None: every cloud (each in its own world frame)
    frame: str = "world"                # world | scene (undone through each cloud's model matrix)
    radius: float | None = None         # world units, the farthest snap (default 1)
    scope: str = "all"                  # all | resident


@message
class MeasureRay:
    TYPE: ClassVar[str] = "measure_ray"
    origin: list                        # 3 float
    direction: list                     # 3 float, any length
    frame: str = "scene"                # scene | world
    radius: float | None = None         # world units around the ray
    radius_px: float | None = None      # pixels of the current view (a cone); default 6 when neither
    scope: str = "resident"             # resident | all
    cloud: int | None = None


@message
class MeasureDistance:
    TYPE: ClassVar[str] = "measure_distance"
    a: str                              # picked point id (p3, or 3)
    b: str


@message
class MeasureList:
    TYPE: ClassVar[str] = "measure_list"


@message
class MeasureClear:
    TYPE: ClassVar[str] = "measure_clear"


@message
class TransformRequest:
    TYPE: ClassVar[str] = "transform"
    cloud: int = 0
    scale: float | None = None          # factor, about the pivot
    rotate_z: float | None = None       # degrees about the scene's z axis through the pivot
    pivot: list | None = None           # 3 float, scene; default the cloud's box centre
    reset: bool = False                 # back to the launcher's arrangement first
    matrix: list | None = None          # 16 float64: set this model matrix instead


@message
class NavigateRequest:
    TYPE: ClassVar[str] = "navigate"
    translate: list | None = None       # 3 float, scene units: move the rig
    yaw: float | None = None            # degrees, turn the rig about the head
    teleport: list | None = None        # 3 float, scene: put the head there
    reset: bool = False                 # rig back to the identity


API_REQUESTS = ("status", "config_get", "config_set", "pose_set", "path_play", "stats",
                "screenshot", "send_input", "shutdown", "measure_pick", "measure_ray", "measure_distance",
                "measure_list", "measure_clear", "transform", "navigate")
#: API requests the launcher forwards to the interaction service as a ``command`` of the same name
INTERACTION_REQUESTS = ("measure_pick", "measure_ray", "measure_distance", "measure_list", "measure_clear",
                        "transform", "navigate")
