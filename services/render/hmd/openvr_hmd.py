"""The OpenVR backend (pyopenvr): poses, optics and hidden-area mesh from the runtime, submit to it.

``probe`` tries ``openvr.init`` and returns one sentence when there is no runtime or no headset,
so ``pcvr run --hmd openvr`` exits with a clear message and code 3 instead of a traceback. Not
exercised on the development machines (no headset); it follows pyopenvr's documented calls.
"""
from __future__ import annotations

import numpy as np

from services.render.hmd import FramePose


def _m34(m) -> np.ndarray:
    out = np.eye(4)
    for r in range(3):
        for c in range(4):
            out[r, c] = m[r][c]
    return out


class _quiet_stderr:
    """libopenvr_api writes its own diagnostics to fd 2; the user gets our one sentence instead."""

    def __enter__(self):
        import os
        self.saved = os.dup(2)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 2)
        os.close(devnull)

    def __exit__(self, *exc):
        import os
        os.dup2(self.saved, 2)
        os.close(self.saved)


def probe() -> str | None:
    try:
        import openvr
    except ImportError:
        return "the openvr HMD needs the openvr package (pip install openvr); use --hmd simulated."
    try:
        with _quiet_stderr():
            installed = openvr.isRuntimeInstalled()
            present = installed and openvr.isHmdPresent()
        if not installed:
            return "no OpenVR runtime is installed (install SteamVR); use --hmd simulated."
        if not present:
            return "no headset is connected to the OpenVR runtime; use --hmd simulated."
    except Exception as exc:  # pyopenvr raises when the shared library cannot load
        return f"OpenVR cannot start here ({exc.__class__.__name__}); use --hmd simulated."
    return None


#: OpenVR's tracking space is y-up (-z forward); pcvr's scene is z-up (yaw 0 looks along +y):
#: (x, y, z)_tracking -> (x, -z, y)_scene. The standing user starts at the scene origin (the first
#: cloud's centre, on its lowest point); navigate actions move the rig from there.
TRACKING_TO_SCENE = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])


class OpenVRHMD:
    kind = "openvr"

    def __init__(self, *, scale: float):
        import openvr
        self.vr = openvr
        self.system = openvr.init(openvr.VRApplication_Scene)
        self.compositor = openvr.VRCompositor()
        w, h = self.system.getRecommendedRenderTargetSize()
        self.size = (max(16, int(w * scale)), max(16, int(h * scale)))
        self.eyes = (openvr.Eye_Left, openvr.Eye_Right)
        self._poses = (openvr.TrackedDevicePose_t * openvr.k_unMaxTrackedDeviceCount)()
        self._tan = []
        self._mesh = []
        for e in self.eyes:
            l, r, t, b = self.system.getProjectionRaw(e)
            self._tan.append((l, r, -t, -b) if t < 0 else (l, r, b, t))
            mesh = self.system.getHiddenAreaMesh(e, openvr.k_eHiddenAreaMesh_Standard)
            uv = np.array([[mesh.pVertexData[i].v[0], mesh.pVertexData[i].v[1]]
                           for i in range(mesh.unTriangleCount * 3)], np.float32)
            self._mesh.append(np.c_[uv[:, 0] * 2 - 1, 1 - uv[:, 1] * 2].astype(np.float32))

    def wait_poses(self) -> FramePose:
        import time
        self.compositor.waitGetPoses(self._poses, None)
        hmd = self._poses[self.vr.k_unTrackedDeviceIndex_Hmd]
        head = TRACKING_TO_SCENE @ (_m34(hmd.mDeviceToAbsoluteTracking) if hmd.bPoseIsValid else np.eye(4))
        return FramePose(head, time.monotonic() + 1 / 90, 0)

    def eye_to_head(self, eye: int) -> np.ndarray:
        return _m34(self.system.getEyeToHeadTransform(self.eyes[eye]))

    def projection(self, eye: int) -> np.ndarray:
        from services.render.hmd.optics import projection
        return projection(self._tan[eye])

    def tangents(self, eye: int) -> tuple:
        return self._tan[eye]

    def hidden_mesh(self, eye: int) -> np.ndarray:
        return self._mesh[eye]

    def submit(self, pipeline, ctx) -> None:
        for i, e in enumerate(self.eyes):
            tex = self.vr.Texture_t()
            tex.handle = pipeline.eye_texture(i).glo
            tex.eType = self.vr.TextureType_OpenGL
            tex.eColorSpace = self.vr.ColorSpace_Gamma
            self.compositor.submit(e, tex)

    def poll_input(self) -> list:
        out = []
        event = self.vr.VREvent_t()
        while self.system.pollNextEvent(event):
            if event.eventType in (self.vr.VREvent_ButtonPress, self.vr.VREvent_ButtonUnpress):
                out.append(("hmd", "button", str(event.data.controller.button),
                            [1.0 if event.eventType == self.vr.VREvent_ButtonPress else 0.0]))
        return out

    def close(self) -> None:
        self.vr.shutdown()
