"""The public socket API (JSON over the launcher's ROUTER): each request with the service that
answers it, and its reply (type ``<request type>_reply``, the request's id, status ok or error).

Why typed both ways: a request's fields, defaults and checks are written once, here. The client
builds the request, the launcher decodes it (a bad field is an error reply before anything
moves), forwards the same message to render or interaction when they answer it, and relays
their typed reply; the client decodes that reply again. SPEC.md lists every field and
``tests/protocol/test_spec.py`` keeps the two in step. Apart from ``protocol.messages`` because
this contract changes only on purpose: scripts, the CLI and the bench drive pcvr by it.

``ANSWERED_BY`` says who answers: ``launcher`` itself, or the service that holds the state the
answer needs (render: the eye images and the simulated head; interaction: the picked points,
measurements and cloud transforms, next to the memory-mapped datasets). A ``check`` method
refuses a request with one sentence when it is built or decoded.
"""

from __future__ import annotations

from dataclasses import field
from typing import Any, ClassVar

from protocol.codec import message
from protocol.head_path import check_rows

# ---- answered by the launcher ------------------------------------------------------------------


@message
class StatusRequest:
    TYPE: ClassVar[str] = "status"
    ANSWERED_BY: ClassVar[str] = "launcher"


@message
class StatusReply:
    TYPE: ClassVar[str] = "status_reply"
    run_id: str
    run_dir: str
    uptime_s: float
    hmd: str
    datasets: list  # absolute dataset paths, cloud order
    pool: dict  # the shared-memory pool (protocol.shm.PoolSpec)
    services: dict  # per service: pid, alive, ready, state, restarts, heartbeat_age_s, ...
    config_seq: int
    frames: int  # frame stats seen
    recent: dict  # summary of the last 90 frames (as stats)
    frame: dict  # the dynamic budget controller's state
    head: list | None  # 16 float64, the newest head-to-scene matrix
    scene: dict  # the clouds' arrangement (models, boxes)


@message
class ConfigGet:
    TYPE: ClassVar[str] = "config_get"
    ANSWERED_BY: ClassVar[str] = "launcher"
    key: str | None = None  # None: every value


@message
class ConfigGetReply:
    TYPE: ClassVar[str] = "config_get_reply"
    values: dict | None = None  # every key (no key asked)
    seq: int | None = None
    key: str | None = None  # one key asked: its value and description
    value: Any = None
    default: Any = None
    help: str | None = None
    choices: list | None = None
    lo: float | None = None
    hi: float | None = None


@message
class ConfigSet:
    TYPE: ClassVar[str] = "config_set"
    ANSWERED_BY: ClassVar[str] = "launcher"
    values: dict  # key: value (typed or text), validated all or nothing

    def check(self) -> None:
        if not isinstance(self.values, dict) or not self.values:
            raise ValueError("config_set needs 'values': a non-empty object of key: value.")


@message
class ConfigSetReply:
    TYPE: ClassVar[str] = "config_set_reply"
    changed: dict  # the keys whose value changed, parsed
    seq: int


@message
class StatsRequest:
    TYPE: ClassVar[str] = "stats"
    ANSWERED_BY: ClassVar[str] = "launcher"
    frames: int = 90
    past: bool = False  # summarise the last N frames already seen instead of the next N

    def check(self) -> None:
        if not 1 <= self.frames <= 20000:
            raise ValueError("stats needs 'frames' between 1 and 20000.")


@message
class StatsReply:
    """Every duration of ``frame_stats`` as mean/p50/p95/p99/max (``n`` values), counts as
    mean/max: percentiles matter more than means in VR (one late frame among 89 is a judder)."""

    TYPE: ClassVar[str] = "stats_reply"
    frames: int  # frames summarised (0: none seen yet)
    frame: dict = field(default_factory=dict)  # the dynamic budget controller's state now
    first_frame: int | None = None
    last_frame: int | None = None
    seconds: float | None = None
    fps: float | None = None
    missed_vsyncs: int = 0
    dropped_stats: int = 0  # frames whose stats did not arrive
    cpu_ms: dict = field(default_factory=dict)
    gpu_ms: dict = field(default_factory=dict)
    wall_ms: dict = field(default_factory=dict)
    drain_ms: dict = field(default_factory=dict)
    upload_ms: dict = field(default_factory=dict)
    draw_ms: dict = field(default_factory=dict)
    submit_ms: dict = field(default_factory=dict)
    pose_to_draw_ms: dict = field(default_factory=dict)
    points: dict = field(default_factory=dict)
    nodes: dict = field(default_factory=dict)
    resident_nodes: dict = field(default_factory=dict)
    resident_points: dict = field(default_factory=dict)
    budget: dict = field(default_factory=dict)  # mean, min, max, last of the frames' budget
    uploads: int = 0
    upload_points: int = 0


@message
class InputRequest:
    TYPE: ClassVar[str] = "send_input"
    ANSWERED_BY: ClassVar[str] = "launcher"
    kind: str  # key | button | axis | move
    code: str
    value: list = field(default_factory=list)


@message
class InputReply:
    TYPE: ClassVar[str] = "send_input_reply"
    sent: bool


@message
class ShutdownRequest:
    TYPE: ClassVar[str] = "shutdown"
    ANSWERED_BY: ClassVar[str] = "launcher"


@message
class ShutdownReply:
    TYPE: ClassVar[str] = "shutdown_reply"
    stopping: bool


# ---- answered by render: the simulated head, the eye images ---------------------------------------


@message
class PoseSet:
    TYPE: ClassVar[str] = "pose_set"
    ANSWERED_BY: ClassVar[str] = "render"
    position: list  # 3 float, scene units
    yaw: float = 0.0  # degrees, 0 looks along +y, positive turns left
    pitch: float = 0.0  # degrees, positive looks up

    def check(self) -> None:
        if len(self.position) != 3 or not all(isinstance(v, (int, float)) for v in self.position):
            raise ValueError("pose_set needs 'position': three numbers.")


@message
class PoseSetReply:
    TYPE: ClassVar[str] = "pose_set_reply"
    position: list
    yaw: float
    pitch: float


@message
class PathPlay:
    TYPE: ClassVar[str] = "path_play"
    ANSWERED_BY: ClassVar[str] = "render"
    path: str = "orbit"  # built-in name (overview, orbit, flyover), a JSON/CSV file, or the name of ``keys``
    speed: float = 1.0
    loop: bool = True
    keys: list | None = None  # the poses themselves, rows t, x, y, z, yaw, pitch (protocol.head_path)

    def check(self) -> None:
        if self.keys is not None:
            check_rows(self.keys, "path_play 'keys'")


@message
class PathPlayReply:
    TYPE: ClassVar[str] = "path_play_reply"
    path: str  # the path's name
    duration_s: float | None  # one pass at this speed (None: a path that stands still)
    loop: bool


@message
class ScreenshotRequest:
    TYPE: ClassVar[str] = "screenshot"
    ANSWERED_BY: ClassVar[str] = "render"
    eye: str = "left"  # left | right

    def check(self) -> None:
        if self.eye not in ("left", "right"):
            raise ValueError("screenshot needs 'eye': left or right.")


@message
class EyeImage:
    """Render's answer to ``screenshot``, on ``launcher_in``: the raw pixels, which the launcher
    encodes as PNG off the frame loop."""

    TYPE: ClassVar[str] = "eye_image"
    width: int
    height: int
    frame: int
    rgba: bytes  # row 0 = top


@message
class ScreenshotReply:
    TYPE: ClassVar[str] = "screenshot_reply"
    width: int
    height: int
    frame: int
    png_base64: str
    format: str = "png"


# ---- answered by interaction: picking, measuring, cloud transforms, navigation (paper 3.4) ------


@message
class MeasurePick:
    TYPE: ClassVar[str] = "measure_pick"
    ANSWERED_BY: ClassVar[str] = "interaction"
    xyz: list  # 3 float, world units of the cloud (frame world) or scene
    cloud: int | None = None  # None: every cloud (each in its own world frame)
    frame: str = "world"  # world | scene (undone through each cloud's model matrix)
    radius: float | None = None  # world units, the farthest snap (default 1)
    scope: str = "all"  # all | resident


@message
class MeasurePickReply:
    """A picked point, as the interaction service keeps it."""

    TYPE: ClassVar[str] = "measure_pick_reply"
    id: str  # p1, p2, ...
    cloud: int
    node: int
    index: int  # row in the node
    world: list  # 3 float64, the cloud's own CRS
    quantized: list  # 3 int, the stored integers
    scene: list  # 3 float64 at pick time
    unit: str  # the CRS's linear unit
    offset: float  # world units from the query point or the ray
    ray_t: float | None  # world units along the ray (None: a point pick)
    how: str
    pick_ms: float
    nodes_read: int


@message
class MeasureRay:
    TYPE: ClassVar[str] = "measure_ray"
    ANSWERED_BY: ClassVar[str] = "interaction"
    origin: list  # 3 float
    direction: list  # 3 float, any length
    frame: str = "scene"  # scene | world
    radius: float | None = None  # world units around the ray
    radius_px: float | None = None  # pixels of the current view (a cone); default 6 when neither
    scope: str = "resident"  # resident | all
    cloud: int | None = None


@message
class MeasureRayReply(MeasurePickReply):
    TYPE: ClassVar[str] = "measure_ray_reply"


@message
class MeasureDistance:
    TYPE: ClassVar[str] = "measure_distance"
    ANSWERED_BY: ClassVar[str] = "interaction"
    a: str  # picked point id (p3, or 3)
    b: str


@message
class MeasureDistanceReply:
    """A measurement, as the interaction service keeps it (world units of ``a``'s cloud)."""

    TYPE: ClassVar[str] = "measure_distance_reply"
    id: str  # m1, m2, ...
    a: str
    b: str
    dx: float  # b - a
    dy: float
    dz: float
    horizontal: float
    vertical: float  # |dz|
    slope: float  # the 3D distance
    slope_angle_deg: float
    azimuth_deg: float  # grid bearing, clockwise from +y
    how: str  # quantized | scene placement
    unit: str
    world_a: list
    world_b: list
    cloud_a: int
    cloud_b: int
    metres_per_unit: float | None = None  # these four when the unit's length is known
    horizontal_m: float | None = None
    vertical_m: float | None = None
    slope_m: float | None = None


@message
class MeasureList:
    TYPE: ClassVar[str] = "measure_list"
    ANSWERED_BY: ClassVar[str] = "interaction"


@message
class MeasureListReply:
    TYPE: ClassVar[str] = "measure_list_reply"
    points: list  # every picked point (as measure_pick_reply)
    measurements: list  # every measurement (as measure_distance_reply)
    pending: str | None  # the trigger's first point, waiting for a second


@message
class MeasureClear:
    TYPE: ClassVar[str] = "measure_clear"
    ANSWERED_BY: ClassVar[str] = "interaction"


@message
class MeasureClearReply:
    TYPE: ClassVar[str] = "measure_clear_reply"
    cleared: int  # measurements removed


@message
class TransformRequest:
    TYPE: ClassVar[str] = "transform"
    ANSWERED_BY: ClassVar[str] = "interaction"
    cloud: int = 0
    scale: float | None = None  # factor, about the pivot
    rotate_z: float | None = None  # degrees about the scene's z axis through the pivot
    pivot: list | None = None  # 3 float, scene; default the cloud's box centre
    reset: bool = False  # back to the launcher's arrangement first
    matrix: list | None = None  # 16 float64: set this model matrix instead


@message
class TransformReply:
    TYPE: ClassVar[str] = "transform_reply"
    cloud: int
    matrix: list  # 16 float64, the new model matrix (world -> scene)
    scale: float
    rotate_z_deg: float
    centre: list  # 3 float64, scene


@message
class NavigateRequest:
    TYPE: ClassVar[str] = "navigate"
    ANSWERED_BY: ClassVar[str] = "interaction"
    translate: list | None = None  # 3 float, scene units: move the rig
    yaw: float | None = None  # degrees, turn the rig about the head
    teleport: list | None = None  # 3 float, scene: put the head there
    reset: bool = False  # rig back to the identity


@message
class NavigateReply:
    """The rig move published to render (a teleport became its translation)."""

    TYPE: ClassVar[str] = "navigate_reply"
    translate: list | None = None
    yaw: float | None = None
    reset: bool = False


#: every request of the API, in SPEC.md's order
REQUESTS: tuple[type, ...] = (
    StatusRequest,
    ConfigGet,
    ConfigSet,
    PoseSet,
    PathPlay,
    StatsRequest,
    ScreenshotRequest,
    InputRequest,
    ShutdownRequest,
    MeasurePick,
    MeasureRay,
    MeasureDistance,
    MeasureList,
    MeasureClear,
    TransformRequest,
    NavigateRequest,
)
BY_TYPE: dict[str, type] = {r.TYPE: r for r in REQUESTS}


def answered_by(service: str) -> tuple[type, ...]:
    """The requests ``service`` answers (render and interaction subscribe to these on ``control``)."""
    return tuple(r for r in REQUESTS if service == r.ANSWERED_BY)
