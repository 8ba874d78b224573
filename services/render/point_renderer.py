"""What the frame loop asks of whatever draws its points, stated once: the multi-pass pipeline
(:class:`services.render.pipeline.PointPipeline`) and the bare GL_POINTS pass
(:class:`services.render.simple_points.SimplePointPass`) both are a :class:`PointRenderer`, and
take the same eyes and draws.

Why an interface and not a base class: the two share no code, only the calls the render service
makes (node uploads keyed by ``node_keys(cloud, node)``, cloud transforms, one frame, the eye
images), so the service can run either one and a test can run the service's logic against a fake.
Only the pipeline draws the measuring overlay and the controller pointers
(:class:`OverlayRenderer`) and the desktop view's heads-up display (:class:`HudRenderer`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class EyeView:
    view: np.ndarray  # 4x4 float64 scene -> eye (eye looks down -z)
    proj: np.ndarray  # 4x4 float64, from the renderer's eye_projection()
    hidden_mesh: np.ndarray | None = None  # (k, 2) float32 NDC triangle vertices, or None


@dataclass(frozen=True)
class NodeDraw:
    """One node of a draw list: its key and point size."""

    key: int
    point_size_px: float = 1.0


@dataclass(frozen=True)
class NodeDraws:
    """A draw list as arrays (keys int64, point sizes float32), in the order to draw: a frame with
    thousands of nodes should not be converted from Python objects one by one."""

    keys: np.ndarray
    point_size_px: np.ndarray
    #: points to draw of each node, its first ones (None: all; fewer: the budget draws it in part)
    counts: np.ndarray | None = None

    @staticmethod
    def of(draws: Sequence[NodeDraw] | NodeDraws) -> NodeDraws:
        if isinstance(draws, NodeDraws):
            return draws
        n = len(draws)
        return NodeDraws(
            np.fromiter((d.key for d in draws), np.int64, n),
            np.fromiter((d.point_size_px for d in draws), np.float32, n),
        )


class PointRenderer(Protocol):
    #: in every frame_stats and the start log line
    name: str
    #: per-eye pixels the renderer draws at
    eye_size: tuple[int, int]

    def configure(self, config: Mapping) -> list[str]:
        """Apply a config; returns one sentence per technique it turns off or cannot honour."""

    def upload(self, key: int, layout: str, count: int, data, origin, model, depth: int, color_scheme: str) -> bool:
        """Copy a node's slot bytes to the GPU (replacing ``key`` if resident); False when there is no room."""

    def evict(self, key: int) -> None:
        """Free a node's GPU memory; unknown keys are ignored."""

    def pool_stats(self) -> dict:
        """GPU memory in points; ``largest_free`` is the largest node that fits in one free range
        without evicting, None where any node fits while the point total does."""

    def set_model(self, keys, model: np.ndarray) -> None:
        """A new float64 model matrix for these resident nodes, from the next frame on."""

    def eye_projection(self, tangents, gl_projection: np.ndarray) -> np.ndarray:
        """The projection this renderer draws an eye with, from the eye's tangents (left, right,
        bottom, top) and the HMD's OpenGL projection."""

    def resize(self, eye_size: tuple[int, int], eyes: int | None = None) -> None:
        """Draw at a new per-eye size (a resized window) from the next frame on; ``eyes`` the
        eye count where it changes (1 for a mono view)."""

    def render(self, eyes: Sequence[EyeView], draws: NodeDraws | Sequence[NodeDraw]) -> dict:
        """Draw the resident part of ``draws`` for each eye; returns at least ``points`` and
        ``nodes`` drawn, and ``gpu_ms`` where the renderer measures it."""

    def read_eye(self, eye: int) -> np.ndarray:
        """(H, W, 4) uint8 of the eye's last image, top row first."""

    def eye_texture(self, eye: int):
        """The eye's last image as the GL texture an HMD submits."""

    def release(self) -> None:
        """Free every GL object."""


@runtime_checkable
class OverlayRenderer(PointRenderer, Protocol):
    def set_overlay(self, points, segments=(), point_colors=None, segment_colors=None, labels=None) -> None:
        """Markers on ``points`` (float64 scene coordinates), a line per segment, a label per line."""

    def set_pointers(self, rays) -> None:
        """Controller rays (origin xyz, direction xyz, scene coordinates) for the next frame."""


@runtime_checkable
class HudRenderer(PointRenderer, Protocol):
    def set_hud(self, lines) -> None:
        """The heads-up display's lines of text for the next frame (none: no display)."""
