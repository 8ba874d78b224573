"""HMD backends: where poses come from and where finished eye images go.

Every backend has the same small surface, used only by the render loop:
``wait_poses() -> FramePose`` (blocks until the next vsync: this is the loop's only wait),
``eye_to_head(eye)``, ``projection(eye)``, ``tangents(eye)``, ``hidden_mesh(eye)``,
``submit(pipeline)``, ``poll_input()``, ``size`` (per-eye pixels; a window's follows its resizes),
``period`` (the refresh period, s: lod keeps its frame-time margin to the vsync) and ``eye_count``
(2, or 1 for the desktop's mono view); the simulated and desktop ones also
take ``set_pose`` and ``play_path``. Backends:

* ``simulated`` -- headless (EGL), the HTC Vive's optics and 90 Hz clock, scripted or replayed heads;
* ``openvr``    -- a real headset through pyopenvr (SteamVR must be running);
* ``desktop``   -- a desktop viewer: one perspective camera in a resizable window, mouse and
  keyboard navigation, where a display and glfw exist;
* ``desktop-stereo`` -- the simulated Vive's two eyes side by side in a window (checking stereo).

:func:`probe` says in one sentence why a backend cannot run here (the launcher checks it before
starting anything, so ``pcvr run --hmd openvr`` without a headset fails at once and clearly).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from protocol import exit_codes

KINDS = ("simulated", "openvr", "desktop", "desktop-stereo")
DESKTOP_KINDS = ("desktop", "desktop-stereo")


class HMDUnavailable(RuntimeError):
    """This backend cannot run on this machine (one sentence, for the user)."""

    exit_code = exit_codes.UNAVAILABLE


@dataclass(frozen=True)
class FramePose:
    head: np.ndarray  # 4x4 head-to-tracking (the render loop applies the rig on top)
    t_display: float  # predicted photon time, monotonic seconds
    missed: int = 0  # vsyncs missed since the previous frame
    pointers: tuple = ()  # per tracked controller: (origin xyz, unit direction xyz), scene frame before the rig


def probe(kind: str) -> str | None:
    if kind == "simulated":
        return None
    if kind == "openvr":
        from services.render.hmd.openvr_hmd import probe as p

        return p()
    if kind in DESKTOP_KINDS:
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            return "the desktop HMD needs a display (no DISPLAY or WAYLAND_DISPLAY here); use --hmd simulated."
        try:
            import glfw  # noqa: F401
        except ImportError:
            return "the desktop HMD needs the glfw package (pip install glfw); use --hmd simulated."
        return None
    return f"unknown HMD {kind!r}; choose one of {', '.join(KINDS)}."


def open_hmd(
    kind: str,
    *,
    scale: float,
    scene: dict,
    path: str | None = None,
    speed: float = 1.0,
    window: tuple[int, int] | None = None,
):
    why = probe(kind)
    if why:
        raise HMDUnavailable(why)
    if kind == "simulated":
        from services.render.hmd.simulated import SimulatedHMD

        return SimulatedHMD(scale=scale, scene=scene, path=path, speed=speed)
    if kind == "openvr":
        from services.render.hmd.openvr_hmd import OpenVRHMD

        return OpenVRHMD(scale=scale)
    if kind == "desktop-stereo":
        from services.render.hmd.desktop_stereo import DesktopStereoHMD

        return DesktopStereoHMD(scale=scale, scene=scene)
    from services.render.hmd.desktop import WINDOW, DesktopHMD

    return DesktopHMD(scene=scene, window=tuple(window or WINDOW), path=path, speed=speed)
