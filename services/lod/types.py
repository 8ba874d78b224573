"""Request and response of one LoD selection: frozen values, so a selection is a pure function.

The service loop builds a :class:`SelectionRequest` per frame (poses, budget, what is resident,
last frame's :class:`Selection` for hysteresis) and gets a :class:`Selection` back. Nothing here
holds state between frames; the caches in :mod:`services.lod.scene` only memoise per-hierarchy
arrays and never change a result.

A selection is stored as numpy columns (struct of arrays) because building one Python object per
drawn node costs more than the whole traversal; the tuple views (:attr:`Selection.draw`, ...) the
issue asks for are built lazily, on first access, for callers that want them.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, NamedTuple

import numpy as np

from protocol.dataset import NodeTable

#: Clip-space depth conventions. OpenGL's default maps depth to [-w, w]; glClipControl
#: (GL_ZERO_TO_ONE) and Direct3D/Vulkan map it to [0, w], and reverse-Z lives there too (near
#: at 1, far at 0; the two depth planes z >= 0 and w - z >= 0 are the same either way round).
DEPTH_RANGES = ("neg_one_to_one", "zero_to_one")


def _mat4(m: Any, what: str, affine: bool = False) -> np.ndarray:
    a = np.array(m, dtype=np.float64)
    if a.shape != (4, 4) or not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be a finite 4x4 matrix, got shape {a.shape}.")
    if affine and (not np.array_equal(a[3], [0.0, 0.0, 0.0, 1.0]) or abs(np.linalg.det(a[:3, :3])) < 1e-300):
        raise ValueError(f"{what} must be an invertible affine matrix (last row 0 0 0 1).")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Eye:
    """One eye: column-vector view and perspective projection matrices (float64) and its viewport."""

    view: np.ndarray
    proj: np.ndarray
    viewport: tuple[int, int]  # (width, height) in pixels
    depth_range: str = "neg_one_to_one"  # or "zero_to_one" (glClipControl, reverse-Z)

    def __post_init__(self) -> None:
        object.__setattr__(self, "view", _mat4(self.view, "Eye.view", affine=True))
        object.__setattr__(self, "proj", _mat4(self.proj, "Eye.proj"))
        w, h = (int(v) for v in self.viewport)
        if w <= 0 or h <= 0:
            raise ValueError(f"Eye.viewport must be positive pixels, got {self.viewport}.")
        object.__setattr__(self, "viewport", (w, h))
        if self.depth_range not in DEPTH_RANGES:
            raise ValueError(f"Eye.depth_range must be one of {DEPTH_RANGES}, got {self.depth_range!r}.")

    @property
    def focal_px(self) -> float:
        """Pixels per unit of view-space tangent: projected size = world size * focal_px / distance."""
        return float(max(abs(self.proj[0, 0]) * self.viewport[0], abs(self.proj[1, 1]) * self.viewport[1]) / 2.0)


@dataclass(frozen=True, eq=False)
class CloudView:
    """A loaded cloud: its hierarchy and its float64 model transform (model -> world)."""

    cloud_id: Hashable
    nodes: NodeTable
    model: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        object.__setattr__(self, "model", _mat4(self.model, "CloudView.model", affine=True))


@dataclass(frozen=True, eq=False)
class SelectionRequest:
    """Everything one selection depends on; the budgets are arguments, never globals.

    ``resident`` is a frozenset of ``(cloud_id, node)`` pairs, or (faster for big sets) a mapping
    ``cloud_id -> array of node ids``; pass the *same object* while nothing changed, its
    conversion is memoised by identity (so never mutate a mapping or its arrays in place: pass a
    new one). ``unavailable``, in the same forms and memoised the same way, names nodes whose
    points do not read (the loader's ``nodes_unreadable``): never requested, and passed through
    to their children as a resident node with no points (:mod:`services.lod.kernel`).
    ``previous`` is last frame's selection (hysteresis).
    """

    clouds: tuple[CloudView, ...]
    eyes: tuple[Eye, ...]
    budget_points: int
    min_node_px: float = 8.0
    resident: frozenset | Mapping[Hashable, Any] = frozenset()
    previous: Selection | None = None
    point_size: str = "adaptive"  # or "fixed"
    point_size_px: float = 2.0  # fixed size, or scale applied to adaptive sizes
    point_size_min_px: float = 1.0
    point_size_max_px: float = 12.0
    hysteresis: float = 0.05  # band granted to `previous`'s nodes: budget, min size, priority
    keep_roots: bool = True  # a cloud in view always offers its root (never detail-culled)
    partial_nodes: bool = False  # draw the first node that does not fit in part (the budget's remainder)
    unavailable: frozenset | Mapping[Hashable, Any] = frozenset()

    def __post_init__(self) -> None:
        object.__setattr__(self, "clouds", tuple(self.clouds))
        object.__setattr__(self, "eyes", tuple(self.eyes))
        if not self.eyes:
            raise ValueError("SelectionRequest needs at least one eye.")
        ids = [c.cloud_id for c in self.clouds]
        if len(set(ids)) != len(ids):
            raise ValueError(f"SelectionRequest has duplicate cloud ids: {ids}.")
        if self.point_size not in ("adaptive", "fixed"):
            raise ValueError(f"point_size must be 'adaptive' or 'fixed', got {self.point_size!r}.")
        if not 0.0 <= self.hysteresis < 1.0:
            raise ValueError(f"hysteresis must be in [0, 1), got {self.hysteresis}.")
        object.__setattr__(self, "budget_points", max(0, int(self.budget_points)))

    @classmethod
    def from_config(
        cls,
        config: Mapping[str, Any],
        clouds,
        eyes,
        *,
        resident=frozenset(),
        previous: Selection | None = None,
        budget_points: int | None = None,
        partial_nodes: bool = False,
        unavailable=frozenset(),
    ) -> SelectionRequest:
        """Take ``min_node_px`` and the point-size keys from a :mod:`protocol.config` dict; the budget
        is ``budget_points`` when given (the dynamic controller's), else the ``budget`` key."""
        return cls(
            clouds=tuple(clouds),
            eyes=tuple(eyes),
            budget_points=int(config["budget"] if budget_points is None else budget_points),
            min_node_px=float(config["min_node_px"]),
            resident=resident,
            previous=previous,
            point_size=str(config["point_size"]),
            point_size_px=float(config["point_size_px"]),
            point_size_min_px=float(config["point_size_min_px"]),
            point_size_max_px=float(config["point_size_max_px"]),
            partial_nodes=partial_nodes,
            unavailable=unavailable,
        )


class DrawItem(NamedTuple):
    """One node to draw. ``distance``: view-space distance from the eyes' midpoint to the node's box
    (0 when inside it), the front-to-back key."""

    cloud_id: Hashable
    node: int
    point_size_px: float
    distance: float


@dataclass(frozen=True)
class SelectionStats:
    visited: int  # nodes whose frustum/size was evaluated
    culled_frustum: int  # evaluated nodes outside both eyes' frusta
    culled_detail: int  # evaluated nodes smaller than min_node_px
    over_budget: int  # nodes left out because the budget was spent
    drawn_nodes: int
    load_nodes: int
    evict_nodes: int
    points_selected: int  # drawn + requested; never above budget_points
    points_drawn: int
    budget_points: int
    time_ms: float  # wall time of this selection
    cold: bool  # per-hierarchy arrays were (re)built during this call
    #: points of the roots in view (with ``keep_roots``): the fewest points that draw every cloud
    #: in view, so the least budget worth giving (the dynamic budget's floor for the next frame)
    points_floor: int = 0
    unavailable_nodes: int = 0  # admitted nodes whose points do not read: passed through to their children

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True, eq=False)
class Selection:
    """The result, as columns. Cloud columns hold indices into ``cloud_ids`` (request order).

    Draw rows are front to back for the eye pair (distance from the eyes' midpoint);
    ``eye_order[e]`` permutes the draw rows into eye ``e``'s own front-to-back order (computed on
    first access: single-pass stereo needs only the pair's).
    Load rows are in priority order (first = most wanted). Evict rows come least wanted first:
    not reached this frame, then lowest priority, deeper nodes before their ancestors.
    """

    cloud_ids: tuple[Hashable, ...]
    draw_cloud: np.ndarray  # int32
    draw_node: np.ndarray  # int64
    draw_point_size_px: np.ndarray  # float32
    draw_distance: np.ndarray  # float64, eye-pair distance to the box
    draw_eye_distance: np.ndarray  # (n, eyes) float64
    draw_priority: np.ndarray  # float64 projected size in px (inf: an eye is inside)
    draw_depth: np.ndarray  # int32 tree depth (the "level" colour scheme wants it)
    load_cloud: np.ndarray
    load_node: np.ndarray
    load_priority: np.ndarray
    evict_cloud: np.ndarray
    evict_node: np.ndarray
    points_selected: int
    points_drawn: int
    stats: SelectionStats
    scene_token: int = -1  # identifies the scene the global indices below refer to
    selected_global: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    cloud_tables: tuple[int, ...] = ()  # id() of each cloud's NodeTable, to map hysteresis across scenes
    #: int64 points to draw of each draw row: its own count, fewer for a partial node (``partial_nodes``)
    draw_count: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))

    def _keys(self, clouds: np.ndarray, nodes: np.ndarray) -> tuple:
        ids = self.cloud_ids
        return tuple((ids[c], int(n)) for c, n in zip(clouds.tolist(), nodes.tolist()))

    @cached_property
    def eye_order(self) -> tuple[np.ndarray, ...]:
        from services.lod.order import front_to_back

        return tuple(
            front_to_back(self.draw_eye_distance[:, e], self.draw_depth) for e in range(self.draw_eye_distance.shape[1])
        )

    @cached_property
    def draw(self) -> tuple[DrawItem, ...]:
        ids = self.cloud_ids
        return tuple(
            DrawItem(ids[c], n, s, d)
            for c, n, s, d in zip(
                self.draw_cloud.tolist(),
                self.draw_node.tolist(),
                self.draw_point_size_px.tolist(),
                self.draw_distance.tolist(),
            )
        )

    @cached_property
    def load(self) -> tuple[tuple[Hashable, int], ...]:
        return self._keys(self.load_cloud, self.load_node)

    @cached_property
    def evict_candidates(self) -> tuple[tuple[Hashable, int], ...]:
        return self._keys(self.evict_cloud, self.evict_node)

    @cached_property
    def drawn_keys(self) -> frozenset:
        return frozenset(self._keys(self.draw_cloud, self.draw_node))

    @cached_property
    def selected_keys(self) -> frozenset:
        """Drawn plus requested nodes: what the budget was spent on."""
        return self.drawn_keys | frozenset(self.load)

    def draw_for_eye(self, eye: int) -> tuple[DrawItem, ...]:
        """The draw list in eye ``eye``'s front-to-back order (distance from that eye)."""
        d = self.draw
        return tuple(d[i] for i in self.eye_order[eye].tolist())
