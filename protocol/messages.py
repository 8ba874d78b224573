"""Every message type of pcvr's runtime, as frozen dataclasses: the body of an :class:`Envelope`.

Why dataclasses and not free dicts: the field names are the contract (``protocol/SPEC.md`` lists
them and ``tests/protocol/test_spec.py`` fails when the two disagree), and a typo in a sender
should fail at the sender, not silently in a reader three processes away.

Why bytes for arrays: a draw list or a load request holds thousands of node ids; numpy arrays as
raw little-endian bytes cost nothing to pack and to read (``np.frombuffer``), and msgpack carries
bytes without copying them into a list. Units are in the field comments and in SPEC.md: times are
seconds on the system monotonic clock, durations in milliseconds, lengths in scene units
(metres for metric datasets), matrices are 16 float64 in row-major order (numpy's ``ravel()``).

Reading is tolerant: :func:`decode` ignores unknown types (returns None) and unknown fields, and
fills missing fields that have defaults; a missing field without a default is a ProtocolError.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from protocol.envelope import Envelope, ProtocolError, make

REGISTRY: dict[str, type] = {}


def message(cls):
    """Class decorator: frozen dataclass registered under its ``TYPE``."""
    cls = dataclass(frozen=True)(cls)
    if cls.TYPE in REGISTRY:
        raise RuntimeError(f"message type {cls.TYPE!r} defined twice")
    REGISTRY[cls.TYPE] = cls
    return cls


def field_names(cls) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


def body_of(msg) -> dict[str, Any]:
    return {f.name: getattr(msg, f.name) for f in dataclasses.fields(msg)}


def envelope(msg, *, sender: str = "", id: str = "") -> Envelope:
    return make(msg.TYPE, body_of(msg), sender=sender, id=id)


def from_body(cls, body: dict[str, Any]):
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in body:
            kwargs[f.name] = body[f.name]
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ProtocolError(f"message {cls.TYPE!r} lacks its field {f.name!r}.")
    return cls(**kwargs)


def decode(env: Envelope):
    """The typed message in ``env``, or None for a type this process does not know."""
    cls = REGISTRY.get(env.type)
    if cls is None:
        return None
    return from_body(cls, env.body)


def arr(data: bytes, dtype) -> np.ndarray:
    """A read-only numpy view of an array field."""
    return np.frombuffer(data, dtype=dtype) if data else np.zeros(0, dtype=dtype)


def node_keys(clouds: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """(cloud, node) pairs as one uint64 per node: cloud in the high 32 bits."""
    return (np.asarray(clouds, np.uint64) << np.uint64(32)) | np.asarray(nodes, np.uint64)


def split_keys(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    keys = np.asarray(keys, np.uint64)
    return (keys >> np.uint64(32)).astype(np.int32), (keys & np.uint64(0xFFFFFFFF)).astype(np.int32)


# ---- lifecycle (every service <-> launcher) ---------------------------------------------------

@message
class Heartbeat:
    TYPE: ClassVar[str] = "heartbeat"
    service: str
    pid: int
    state: str = ""                     # one line: what the service is doing now
    counters: dict = field(default_factory=dict)


@message
class Config:
    TYPE: ClassVar[str] = "config"
    values: dict                        # every runtime key (protocol.config), full snapshot
    seq: int = 0                        # increases with every change
    changed: list = field(default_factory=list)


@message
class Command:
    TYPE: ClassVar[str] = "command"
    target: str                         # service that executes it
    name: str                           # screenshot | pose_set | path_play | path_stop
    args: dict = field(default_factory=dict)


@message
class CommandReply:
    TYPE: ClassVar[str] = "command_reply"
    name: str
    result: dict = field(default_factory=dict)


@message
class Stop:
    TYPE: ClassVar[str] = "stop"
    target: str = "*"                   # service name or * for all


# ---- the frame loop (render -> lod, launcher; lod -> render) ------------------------------------

@message
class Pose:
    TYPE: ClassVar[str] = "pose"
    frame: int
    t_display: float                    # s, predicted photon time of this frame
    head: list                          # 16 float64: head-to-scene matrix
    views: list                         # [left, right]: 16 float64 each, scene-to-eye
    projs: list                         # [left, right]: 16 float64 each, eye-to-clip
    tangents: list                      # [left, right]: (left, right, bottom, top) tangents
    width: int                          # per-eye render target, pixels
    height: int


@message
class DrawList:
    TYPE: ClassVar[str] = "draw_list"
    frame: int                          # pose frame this list answers
    pose_ts: float                      # s, envelope ts of that pose (latency measurement)
    clouds: bytes                       # int32[n]
    nodes: bytes                        # int32[n], front to back
    sizes: bytes                        # float32[n], point size in pixels
    scheme: str = "rgb"
    budget: int = 0                     # points, the budget used for this selection
    points: int = 0                     # points in the list


@message
class Resident:
    TYPE: ClassVar[str] = "resident"
    frame: int
    keys: bytes                         # uint64[n], node_keys of nodes on the GPU in ``scheme``
    scheme: str = "rgb"
    stale: bytes = b""                  # uint64[m], nodes on the GPU in another scheme (still drawn)


@message
class FrameStats:
    TYPE: ClassVar[str] = "frame_stats"
    frame: int
    cpu_ms: float                       # render main thread CPU time this frame, excluding vsync wait
    gpu_ms: float                       # GPU time of the draw (timer query; llvmpipe: CPU threads)
    wall_ms: float                      # wall time from pose to submit done
    drain_ms: float                     # wall time per phase
    upload_ms: float
    draw_ms: float
    submit_ms: float
    points: int                         # points drawn (per eye)
    nodes: int                          # nodes drawn
    uploads: int                        # nodes uploaded this frame
    upload_points: int = 0
    resident_nodes: int = 0
    resident_points: int = 0
    missed: int = 0                     # vsyncs missed before this frame
    draw_list_frame: int = -1           # pose frame of the draw list drawn
    pose_to_draw_ms: float = -1.0       # pose publish -> its draw list received (when new)
    overhead_ms: float = 0.0            # main-thread CPU outside pipeline.render and submit (the runtime's own)
    pipeline: str = ""                  # pipeline | simple_points
    load_ms: list = field(default_factory=list)  # per node uploaded this frame: first requested -> on the GPU
    lod_answer_ms: float = -1.0         # pose publish -> lod sent the answering draw list; -1 when none new
    budget: int = -1                    # points: the budget of the draw list drawn (lod's dynamic budget); -1 before the first


# ---- loading (lod -> loader -> render -> loader) ----------------------------------------------

@message
class LoadRequest:
    TYPE: ClassVar[str] = "load_request"
    seq: int
    clouds: bytes                       # int32[n]
    nodes: bytes                        # int32[n], highest priority first; replaces earlier requests
    scheme: str = "rgb"


@message
class NodeReady:
    TYPE: ClassVar[str] = "node_ready"
    epoch: int                          # loader instance; slots of other epochs are stale
    slot: int
    cloud: int
    node: int
    count: int                          # points
    layout: str                         # protocol.point_layout layout name
    scheme: str
    origin: list                        # 3 float64, node origin in dataset world units
    depth: int
    nbytes: int
    requested_ts: float = 0.0           # s, ts of the load request that asked for it
    read_ms: float = 0.0
    gen: int = 0                        # the slot's generation when written (pool header)


@message
class SlotRelease:
    TYPE: ClassVar[str] = "slot_release"
    epoch: int
    slots: list                         # [slot, gen] pairs render has copied (or dropped); gen: node_ready.gen


@message
class LoaderHello:
    TYPE: ClassVar[str] = "loader_hello"
    epoch: int
    slots: int
    slot_bytes: int


@message
class RenderHello:
    TYPE: ClassVar[str] = "render_hello"
    instance: str


# ---- interaction ------------------------------------------------------------------------------

@message
class InputEvent:
    TYPE: ClassVar[str] = "input"
    source: str                         # hmd | keyboard | mouse | api
    kind: str                           # key | button | axis | move
    code: str                           # e.g. "w", "trigger", "trackpad"
    value: list = field(default_factory=list)


@message
class Action:
    TYPE: ClassVar[str] = "action"
    name: str                           # navigate | set_config | shutdown | cloud_transform | cycle_config
    args: dict = field(default_factory=dict)


@message
class Overlay:
    TYPE: ClassVar[str] = "overlay"
    seq: int                            # increases with every change (the same seq again: nothing new)
    clouds: bytes = b""                 # int32[n], cloud of each picked point
    points: bytes = b""                 # float64[n, 3], picked points in their cloud's world coordinates
    segments: bytes = b""               # int32[m, 2], indices into points: one line per measurement
    labels: list = field(default_factory=list)   # per measurement: its text (distance and CRS unit)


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
