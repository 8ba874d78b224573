"""The OpenVR backend (pyopenvr): poses, optics and hidden-area mesh from the runtime, submit to it.

``probe`` tries ``openvr.init`` and returns one sentence when there is no runtime or no headset,
so ``pcvr run --hmd openvr`` exits with a clear message and code 3 instead of a traceback. The
runtime calls cannot run on the development machines (no headset); what they return goes through
pure functions (projection tangents, hidden-area mesh to NDC, controller pose to a pick ray,
button events) that the tests exercise with pyopenvr's own structures.
"""

from __future__ import annotations

import numpy as np

from services.render.hmd import FramePose, HMDUnavailable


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

#: EVRButtonId values (pyopenvr's k_EButton_*): the interaction service names them (OPENVR_BUTTONS)
BUTTON_GRIP, BUTTON_TOUCHPAD, BUTTON_TRIGGER = 2, 32, 33


# ---- pure conversions (no runtime needed; tested in tests/services/render/hmd/test_hmd_openvr.py) ----


def tangents_from_raw(left: float, right: float, top: float, bottom: float) -> tuple[float, float, float, float]:
    """``IVRSystem::GetProjectionRaw``'s (left, right, top, bottom) -> our (left, right, bottom, top).

    The runtime's ``top``/``bottom`` labels are swapped relative to a y-up frustum (ValveSoftware/openvr
    issues #110, #254, #816): a Vive reports top -1.47 and bottom +1.47, a Rift top -1.11 (its lower
    edge, the larger half) and bottom +0.89. So the y-up bottom edge is the smaller value and the top
    edge the larger, whichever label the runtime puts on them.
    """
    lo, hi = min(top, bottom), max(top, bottom)
    return float(left), float(right), float(lo), float(hi)


def hidden_mesh_ndc(uv) -> np.ndarray:
    """``GetHiddenAreaMesh`` vertices ([0, 1] texture space, origin at the bottom left as an OpenGL
    texture) -> NDC (x right, y up, -1..1) for the pipeline's mask pass: ``(2u - 1, 2v - 1)``.

    The eye textures are OpenGL textures (row 0 at the bottom) that the compositor reads as such,
    so the mask's v axis runs the same way as the texture's: no flip.
    """
    a = np.asarray(uv, np.float64).reshape(-1, 2)
    if len(a) % 3:
        raise ValueError(f"a hidden-area mesh has three vertices per triangle, got {len(a)}")
    return (a * 2.0 - 1.0).astype(np.float32)


def mesh_uv(mesh) -> list[tuple[float, float]]:
    """The vertices of an ``openvr.HiddenAreaMesh_t`` (three per triangle); none when the HMD has none."""
    if not mesh.pVertexData or not mesh.unTriangleCount:
        return []
    return [
        (float(mesh.pVertexData[i].v[0]), float(mesh.pVertexData[i].v[1])) for i in range(int(mesh.unTriangleCount) * 3)
    ]


def m34(m) -> np.ndarray:
    """An ``HmdMatrix34_t`` (or any 3x4 nested sequence) as a 4x4 float64 matrix."""
    out = np.eye(4)
    for r in range(3):
        for c in range(4):
            out[r, c] = m[r][c]
    return out


_m34 = m34


def controller_ray(device_to_tracking) -> tuple[list[float], list[float]]:
    """A controller's pointing ray in the scene frame before the rig: (origin xyz, unit direction xyz).

    ``device_to_tracking`` is the pose's ``mDeviceToAbsoluteTracking`` (3x4 or 4x4). A controller
    points along its own -z (OpenVR's convention for every tracked device).
    """
    m = np.asarray(device_to_tracking, np.float64)
    if m.shape == (3, 4):
        m = np.vstack([m, [0.0, 0.0, 0.0, 1.0]])
    s = TRACKING_TO_SCENE @ m
    d = -s[:3, 2]
    n = float(np.linalg.norm(d))
    if not n > 0:
        raise ValueError("the controller pose has no orientation")
    return s[:3, 3].tolist(), (d / n).tolist()


def button_event(button: int, pressed: bool, pose=None, axis=None) -> list[tuple]:
    """Input events for one button press or release (the render loop publishes them as ``input``).

    A trigger *press* carries its controller's ray when the pose is valid: value =
    ``[1, ox, oy, oz, dx, dy, dz]`` (float64, scene frame before the rig; render applies the rig),
    which interaction picks along. A touchpad press also reports the pad's position as a
    ``trackpad`` axis event (locomotion, or scale/rotate while the grip is held).
    """
    value = [1.0 if pressed else 0.0]
    if pressed and button == BUTTON_TRIGGER and pose is not None:
        origin, direction = controller_ray(pose)
        value += [float(v) for v in origin] + [float(v) for v in direction]
    out = [("hmd", "button", str(int(button)), value)]
    if pressed and button == BUTTON_TOUCHPAD and axis is not None:
        out.append(("hmd", "axis", "trackpad", [float(axis[0]), float(axis[1])]))
    return out


def pointer_rays(poses, is_controller) -> tuple:
    """Every tracked controller's pointing ray (see :func:`controller_ray`) from a
    ``TrackedDevicePose_t`` array; ``is_controller(index)`` says which devices are controllers.
    Invalid poses are left out (a controller out of the base stations' view has no ray)."""
    rays = []
    for i in range(1, len(poses)):  # 0 is the HMD
        p = poses[i]
        if not p.bPoseIsValid or not is_controller(i):
            continue
        try:
            rays.append(tuple(controller_ray(m34(p.mDeviceToAbsoluteTracking))))
        except ValueError:
            continue
    return tuple(rays)


class OpenVRHMD:
    kind = "openvr"
    eye_count = 2

    def __init__(self, *, scale: float):
        import openvr

        self.vr = openvr
        try:
            self.system = openvr.init(openvr.VRApplication_Scene)
        except Exception as exc:  # openvr.error_code.InitError_*: no SteamVR, no headset, ...
            raise HMDUnavailable(
                f"the openvr HMD could not start ({exc.__class__.__name__}: is SteamVR "
                "running with a headset connected?); use --hmd simulated."
            ) from None
        self.compositor = openvr.VRCompositor()
        w, h = self.system.getRecommendedRenderTargetSize()
        self.size = (max(16, int(w * scale)), max(16, int(h * scale)))
        self.eyes = (openvr.Eye_Left, openvr.Eye_Right)
        self._poses = (openvr.TrackedDevicePose_t * openvr.k_unMaxTrackedDeviceCount)()
        try:
            self.period = 1.0 / float(
                self.system.getFloatTrackedDeviceProperty(
                    openvr.k_unTrackedDeviceIndex_Hmd, openvr.Prop_DisplayFrequency_Float
                )
            )
        except Exception:
            self.period = 1.0 / 90.0
        self._tan = []
        self._mesh = []
        for e in self.eyes:
            self._tan.append(tangents_from_raw(*self.system.getProjectionRaw(e)))
            mesh = self.system.getHiddenAreaMesh(e, openvr.k_eHiddenAreaMesh_Standard)
            uv = mesh_uv(mesh)
            self._mesh.append(hidden_mesh_ndc(uv) if uv else np.zeros((0, 2), np.float32))
        self._submit_errors = 0

    def wait_poses(self) -> FramePose:
        import time

        self.compositor.waitGetPoses(self._poses, None)
        hmd = self._poses[self.vr.k_unTrackedDeviceIndex_Hmd]
        head = TRACKING_TO_SCENE @ (m34(hmd.mDeviceToAbsoluteTracking) if hmd.bPoseIsValid else np.eye(4))
        rays = pointer_rays(self._poses, self._is_controller)
        # waitGetPoses returns "running start" before the frame: its photons are about a frame out
        return FramePose(head, time.monotonic() + self.period, 0, rays)

    def _is_controller(self, index: int) -> bool:
        return self.system.getTrackedDeviceClass(index) == self.vr.TrackedDeviceClass_Controller

    def eye_to_head(self, eye: int) -> np.ndarray:
        return m34(self.system.getEyeToHeadTransform(self.eyes[eye]))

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
            try:
                self.compositor.submit(e, tex)
            except self.vr.error_code.CompositorError:
                # e.g. DoNotHaveFocus (the dashboard is up): skip the frame, keep the loop running
                self._submit_errors += 1
        ctx.finish()  # hand the driver the frame now (pyopenvr: glFlush after both submits)

    def poll_input(self) -> list:
        out = []
        vr = self.vr
        event = vr.VREvent_t()
        while self.system.pollNextEvent(event):
            if event.eventType not in (vr.VREvent_ButtonPress, vr.VREvent_ButtonUnpress):
                continue
            pressed = event.eventType == vr.VREvent_ButtonPress
            button = int(event.data.controller.button)
            pose = axis = None
            if pressed and button in (BUTTON_TRIGGER, BUTTON_TOUCHPAD):
                ok, state, tracked = self.system.getControllerStateWithPose(
                    vr.TrackingUniverseStanding, event.trackedDeviceIndex
                )
                if ok and tracked.bPoseIsValid:
                    pose = m34(tracked.mDeviceToAbsoluteTracking)
                if ok:
                    axis = (state.rAxis[0].x, state.rAxis[0].y)
            out += button_event(button, pressed, pose, axis)
        return out

    def close(self) -> None:
        self.vr.shutdown()
