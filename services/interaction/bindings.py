"""Input bindings of the interaction service: one input event -> zero or more actions (pure).

Keys (desktop), HMD buttons (OpenVR's numeric ids or names), the trackpad axis and mouse drags;
the desktop view's mouse (orbit and pan drags, the wheel, a double click), its held fly keys and
its view keys become navigation intents (:data:`NAVIGATION`, moved by
:class:`services.interaction.navigation.Navigator`).
Transforms from a drag or the trackpad are a stream (many per second) and carry ``stream: True``:
the service saves those at most twice a second, and a one-off transform (``[`` ``]`` ``=`` ``-``,
the API) at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from protocol import config as cfg
from protocol import messages as M


@dataclass(frozen=True)
class Intent:
    """An input the interaction service acts on itself, because it needs the scene model: ``grip``
    (held or not), ``pick``, ``measure_clear``, ``transform``, ``teleport``, ``menu`` (nothing is
    bound to the menu button yet), and the desktop view's :data:`NAVIGATION`."""

    name: str
    args: dict = field(default_factory=dict)


MOVE_KEYS = {"w": (0, 1, 0), "s": (0, -1, 0), "a": (-1, 0, 0), "d": (1, 0, 0), "r": (0, 0, 1), "f": (0, 0, -1)}
TURN_KEYS = {"left": 15.0, "right": -15.0, "q": 15.0, "e": -15.0}
TOGGLE_KEYS = {
    "h": "hidden_mesh",
    "p": "paraboloids",
    "l": "edl",
    "o": "ssao",
    "i": "fill",
    "b": "blur",
    "v": "reverse_painter",
    "x": "single_pass_stereo",
    "f1": "hud",
}
VIEW_KEYS = {"z": "fit", "home": "fit", "u": "top"}  # the desktop view: everything in view, straight down
#: the desktop view's mouse (button, drag, scroll, click) and flight: intents the navigator turns into moves
NAVIGATION = ("drag", "orbit", "pan", "zoom", "fly", "fit", "top")
SCHEME_KEYS = {str(i + 1): s for i, s in enumerate(cfg.COLOR_SCHEMES)}
ROTATE_KEYS = {"[": 15.0, "]": -15.0}
SCALE_KEYS = {"=": 1.25, "+": 1.25, "-": 1 / 1.25}
#: OpenVR's numeric button ids (EVRButtonId) -> our names
OPENVR_BUTTONS = {"33": "trigger", "2": "grip", "1": "menu", "32": "trackpad"}

#: the desktop view's bindings as ``pcvr run --help`` and the README list them
DESKTOP_HELP = """\
desktop view (--hmd desktop): mouse and keys
  left drag           orbit about the picked point (or the data at the centre of the view)
  right / middle drag pan
  wheel               zoom to the cursor
  double click        pick a point: two picks measure; the point becomes the orbit centre
  W A S D             fly forward, left, back, right (R F: up, down) at a speed set by the scene
  Q E, left right     turn 15 degrees
  Z, Home             fit everything in view
  U                   top view (north up)
  M, N                pick along the line of sight; clear the measurements
  1-6, C              colour scheme (C: the next one)
  F1                  heads-up display on / off (config hud)
  L O I B P           EDL, SSAO, hole filling, blur, paraboloids on / off
  [ ] = -             rotate, scale the cloud last picked on
  0, Esc              back to the start view; quit
"""

DRAG_DEG_PER_PX = 0.25  # grip + mouse drag: rotation
DRAG_SCALE_PER_PX = 0.005  # grip + mouse drag up: scale up (exp)
PAD_DEG = 5.0  # grip + trackpad x: degrees per event at full deflection
PAD_SCALE = 0.05  # grip + trackpad y: relative scale per event at full deflection


def map_event(ev: M.InputEvent, config: dict, step: float, grip: bool = False) -> list:
    """Pure mapping from one input event to what it asks for (pressed keys and buttons; grip also
    on release): :class:`Intent` for the service itself, or a message it publishes as it is
    (:class:`~protocol.messages.RigMove`, ``ConfigChange``, ``ShutdownAsked``).

    ``grip``: whether the grip (or ``g``) is held: then drags and the trackpad scale and rotate.
    """
    pressed = not ev.value or float(ev.value[0]) > 0.5
    code = ev.code.lower()
    if ev.kind == "button":
        code = OPENVR_BUTTONS.get(code, code)
    if (ev.kind == "button" and code == "grip") or (ev.kind == "key" and code == "g"):
        return [Intent("grip", {"held": pressed})]
    if ev.kind == "button" and code in ("orbit", "pan") and len(ev.value) >= 3:  # a drag starts or ends
        return [Intent("drag", {"what": code, "held": pressed, "x": float(ev.value[1]), "y": float(ev.value[2])})]
    if ev.kind in ("key", "button") and not pressed:
        return []
    if ev.kind == "key":
        if code in MOVE_KEYS:
            return [M.RigMove(translate=[c * step for c in MOVE_KEYS[code]])]
        if code in TURN_KEYS:
            return [M.RigMove(yaw=TURN_KEYS[code])]
        if code in TOGGLE_KEYS:
            k = TOGGLE_KEYS[code]
            return [M.ConfigChange({k: not bool(config.get(k))})]
        if code == "c":
            schemes = cfg.COLOR_SCHEMES
            nxt = schemes[(schemes.index(config.get("color_scheme", "rgb")) + 1) % len(schemes)]
            return [M.ConfigChange({"color_scheme": nxt})]
        if code in SCHEME_KEYS:
            return [M.ConfigChange({"color_scheme": SCHEME_KEYS[code]})]
        if code == "0":
            return [M.RigMove(reset=True)]
        if code in ("escape", "quit"):
            return [M.ShutdownAsked(ev.source)]
        if code == "m":
            return [Intent("pick", {"source": ev.source})]
        if code == "n":
            return [Intent("measure_clear", {"source": ev.source})]
        if code in ROTATE_KEYS:
            return [Intent("transform", {"rotate_z": ROTATE_KEYS[code]})]
        if code in SCALE_KEYS:
            return [Intent("transform", {"scale": SCALE_KEYS[code]})]
        if code == "t":
            return [Intent("teleport", {"source": ev.source})]
        if code in VIEW_KEYS:
            return [Intent(VIEW_KEYS[code])]
    elif ev.kind == "button" and code == "trigger":
        args = {"source": ev.source}
        if len(ev.value) >= 7:  # a controller ray in the scene frame: pressed, origin, direction
            args["ray"] = [float(v) for v in ev.value[1:7]]
        return [Intent("pick", args)]
    elif ev.kind == "button" and code == "menu":
        return [Intent("menu", {"source": ev.source})]
    elif ev.kind == "axis" and code == "trackpad" and len(ev.value) >= 2:
        x, y = float(ev.value[0]), float(ev.value[1])
        if grip:
            return [Intent("transform", {"rotate_z": -x * PAD_DEG, "scale": 1.0 + y * PAD_SCALE, "stream": True})]
        return [M.RigMove(translate=[x * step, y * step, 0.0])]
    elif ev.kind == "drag" and code in ("orbit", "pan") and len(ev.value) >= 4:
        dx, dy, x, y = (float(v) for v in ev.value[:4])
        return [Intent(code, {"dx": dx, "dy": dy, "x": x, "y": y})]
    elif ev.kind == "scroll" and code == "zoom" and len(ev.value) >= 3:
        return [Intent("zoom", {"steps": float(ev.value[0]), "x": float(ev.value[1]), "y": float(ev.value[2])})]
    elif ev.kind == "click" and code == "pick" and len(ev.value) >= 2:
        return [Intent("pick", {"source": ev.source, "cursor": [float(ev.value[0]), float(ev.value[1])]})]
    elif ev.kind == "fly" and len(ev.value) >= 4:
        return [Intent("fly", {"move": [float(v) for v in ev.value[:3]], "seconds": float(ev.value[3])})]
    elif ev.kind == "move" and code == "look" and len(ev.value) >= 2:
        dx, dy = float(ev.value[0]), float(ev.value[1])
        if grip:
            return [
                Intent(
                    "transform",
                    {"rotate_z": dx * DRAG_DEG_PER_PX, "scale": math.exp(-dy * DRAG_SCALE_PER_PX), "stream": True},
                )
            ]
        return [M.RigMove(yaw=-dx * 0.2)]
    return []
