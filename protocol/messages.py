"""The messages pcvr's processes send each other (msgpack over ZeroMQ, never the public API):
lifecycle, the frame loop, loading, interaction.

Why apart from the API (``protocol.api``): these change with the runtime's internals and are read
at 90 Hz; the API is the public contract that scripts and the CLI rely on. Both register in the
one registry of ``protocol.codec``. Units: times are seconds on the system monotonic clock,
durations in milliseconds, lengths in scene units, matrices 16 float64 row-major; array fields
are numpy arrays of their declared dtype (raw little-endian bytes on the wire).
"""

from __future__ import annotations

from dataclasses import field
from typing import ClassVar

import numpy as np

from protocol.codec import array, message


def node_keys(clouds, nodes) -> np.ndarray:
    """(cloud, node) pairs as one uint64 per node: cloud in the high 32 bits (``resident.keys``)."""
    return (np.asarray(clouds, np.uint64) << np.uint64(32)) | np.asarray(nodes, np.uint64)


def split_keys(keys) -> tuple[np.ndarray, np.ndarray]:
    keys = np.asarray(keys, np.uint64)
    return (keys >> np.uint64(32)).astype(np.int32), (keys & np.uint64(0xFFFFFFFF)).astype(np.int32)


# ---- lifecycle (every service <-> launcher) ---------------------------------------------------


@message
class Heartbeat:
    TYPE: ClassVar[str] = "heartbeat"
    service: str
    pid: int
    state: str = ""  # one line: what the service is doing now
    counters: dict = field(default_factory=dict)
    starting: bool = False  # its start-up work (lod: loading its kernels) goes on beside the loop


@message
class Config:
    TYPE: ClassVar[str] = "config"
    values: dict  # every runtime key (protocol.config), full snapshot
    seq: int = 0  # increases with every change
    changed: list = field(default_factory=list)


@message
class Stop:
    TYPE: ClassVar[str] = "stop"
    target: str = "*"  # service name or * for all


# ---- the frame loop (render -> lod, launcher; lod -> render) ------------------------------------


@message
class Pose:
    TYPE: ClassVar[str] = "pose"
    frame: int
    t_display: float  # s, predicted photon time of this frame
    head: list  # 16 float64: head-to-scene matrix
    views: list  # per eye ([left, right], or the desktop's one): 16 float64 each, scene-to-eye
    projs: list  # per eye: 16 float64 each, eye-to-clip
    tangents: list  # per eye: (left, right, bottom, top) tangents
    width: int  # per-eye render target, pixels
    height: int


@message
class DrawList:
    TYPE: ClassVar[str] = "draw_list"
    frame: int  # pose frame this list answers
    pose_ts: float  # s, envelope ts of that pose (latency measurement)
    clouds: np.ndarray = array(np.int32)
    nodes: np.ndarray = array(np.int32)  # front to back
    sizes: np.ndarray = array(np.float32)  # point size in pixels
    scheme: str = "rgb"
    budget: int = 0  # points, the budget used for this selection
    points: int = 0  # points in the list
    counts: np.ndarray = array(np.int32, optional=True)  # points to draw per node (fewer: a partial node)


@message
class Resident:
    TYPE: ClassVar[str] = "resident"
    frame: int
    keys: np.ndarray = array(np.uint64)  # node_keys of nodes on the GPU in ``scheme``
    scheme: str = "rgb"
    stale: np.ndarray = array(np.uint64, optional=True)  # nodes on the GPU in another scheme (still drawn)


@message
class FrameStats:
    TYPE: ClassVar[str] = "frame_stats"
    frame: int
    cpu_ms: float  # render main thread CPU time this frame, excluding vsync wait
    gpu_ms: float  # GPU time of the draw (timer query; llvmpipe: CPU threads)
    wall_ms: float  # wall time from pose to submit done
    drain_ms: float  # wall time per phase
    upload_ms: float
    draw_ms: float
    submit_ms: float
    points: int  # points drawn (per eye)
    nodes: int  # nodes drawn
    uploads: int  # nodes uploaded this frame
    upload_points: int = 0
    resident_nodes: int = 0
    resident_points: int = 0
    missed: int = 0  # vsyncs missed before this frame
    draw_list_frame: int = -1  # pose frame of the draw list drawn
    pose_to_draw_ms: float = -1.0  # pose publish -> its draw list received (when new)
    overhead_ms: float = 0.0  # main-thread CPU outside pipeline.render and submit (the runtime's own)
    pipeline: str = ""  # pipeline | simple_points
    load_ms: list = field(default_factory=list)  # per node uploaded this frame: first requested -> on the GPU
    lod_answer_ms: float = -1.0  # pose publish -> lod sent the answering draw list; -1 when none new
    budget: int = -1  # points: the budget of the draw list drawn (lod's dynamic budget); -1 before the first
    vsync_ms: float = 0.0  # the display's refresh period; 0 where frames are shown without one


# ---- loading (lod -> loader -> render -> loader) ----------------------------------------------


@message
class LoadRequest:
    TYPE: ClassVar[str] = "load_request"
    seq: int
    clouds: np.ndarray = array(np.int32)
    nodes: np.ndarray = array(np.int32)  # highest priority first; replaces earlier requests
    scheme: str = "rgb"


@message
class NodeReady:
    TYPE: ClassVar[str] = "node_ready"
    epoch: int  # loader instance; slots of other epochs are stale
    slot: int
    cloud: int
    node: int
    count: int  # points
    layout: str  # protocol.point_layout layout name
    scheme: str
    origin: list  # 3 float64, node origin in dataset world units
    depth: int
    nbytes: int
    requested_ts: float = 0.0  # s, ts of the load request that asked for it
    read_ms: float = 0.0
    gen: int = 0  # the slot's generation when written (pool header)


@message
class NodesUnreadable:
    """Loader to lod, relayed by render (``render_in`` -> ``render_pub``, the way loading news
    reaches lod as ``resident``): these nodes do not read (their points file truncated or
    corrupted), so lod stops asking for them and selects below them. Sent when a read fails and in
    answer to any ``load_request`` that still names one, so a restarted lod (or a relay lost to a
    restarting render) learns them again from its next request."""

    TYPE: ClassVar[str] = "nodes_unreadable"
    clouds: np.ndarray = array(np.int32)
    nodes: np.ndarray = array(np.int32)


@message
class SlotRelease:
    TYPE: ClassVar[str] = "slot_release"
    epoch: int
    slots: list  # [slot, gen] pairs render has copied (or dropped); gen: node_ready.gen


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
    source: str  # hmd | keyboard | mouse | api
    kind: str  # key | button | axis | move | fly | drag | scroll | click
    code: str  # e.g. "w", "trigger", "trackpad"
    value: list = field(default_factory=list)


@message
class RigMove:
    """Interaction to render: move the viewer's rig (any HMD)."""

    TYPE: ClassVar[str] = "rig_move"
    translate: list | None = None  # 3 float, scene units
    yaw: float | None = None  # degrees, turn about the vertical through the pivot (the head)
    reset: bool = False  # rig back to the identity (after the move)
    pitch: float | None = None  # degrees, tilt the view up about the head's horizontal axis through the pivot
    pivot: list | None = None  # 3 float, scene units: what yaw and pitch turn about (None: the head)
    place: list | None = None  # 16 float64: put the head here (head-to-scene), before the rest

    def check(self) -> None:
        for name in ("translate", "pivot"):
            v = getattr(self, name)
            if v is not None and (len(v) != 3 or not np.isfinite(np.asarray(v, np.float64)).all()):
                raise ValueError(f"rig_move: {name} must be three finite numbers")
        for name in ("yaw", "pitch"):
            v = getattr(self, name)
            if v is not None and not np.isfinite(v):
                raise ValueError(f"rig_move: {name} must be finite")
        if self.place is not None and (len(self.place) != 16 or not np.isfinite(np.asarray(self.place)).all()):
            raise ValueError("rig_move: place must be 16 finite numbers (a 4x4 head matrix)")


@message
class CloudModel:
    """Interaction to render and lod: a cloud's whole model matrix (not a delta), on every change
    and every second (a restarted render or lod catches up; the same matrix twice is a no-op)."""

    TYPE: ClassVar[str] = "cloud_model"
    cloud: int
    matrix: np.ndarray = array(np.float64, width=4)  # world -> scene, 4 rows

    def check(self) -> None:
        if self.matrix.shape != (4, 4) or not np.isfinite(self.matrix).all():
            raise ValueError("cloud_model: the matrix must be 16 finite numbers")


@message
class ConfigChange:
    """Interaction to the launcher: the user switched a technique (a key, a button); the launcher
    validates it and publishes the new config to everyone."""

    TYPE: ClassVar[str] = "config_change"
    values: dict


@message
class ShutdownAsked:
    """Interaction to the launcher: the user asked to stop (Esc, the desktop window closed)."""

    TYPE: ClassVar[str] = "shutdown_asked"
    source: str = ""


@message
class Overlay:
    TYPE: ClassVar[str] = "overlay"
    seq: int  # increases with every change (the same seq again: nothing new)
    clouds: np.ndarray = array(np.int32, optional=True)  # cloud of each picked point
    points: np.ndarray = array(np.float64, width=3, optional=True)  # in their cloud's world coordinates
    segments: np.ndarray = array(np.int32, width=2, optional=True)  # indices into points: one per measurement
    labels: list = field(default_factory=list)  # per measurement: its text (distance and CRS unit)
