"""Input events -> what they ask for: rig moves, config changes and intents for the service."""

import pytest

from protocol import messages as M
from protocol.config import defaults
from services.interaction.bindings import Intent, map_event


def ev(code, kind="key", value=(1.0,)):
    return M.InputEvent("keyboard", kind, code, list(value))


def test_movement_and_turning():
    (a,) = map_event(ev("w"), defaults(), 2.0)
    assert a == M.RigMove(translate=[0, 2.0, 0])
    (a,) = map_event(ev("left"), defaults(), 2.0)
    assert a == M.RigMove(yaw=15.0)
    assert map_event(ev("w", value=(0.0,)), defaults(), 2.0) == []  # key release


def test_config_actions():
    (a,) = map_event(ev("c"), defaults(), 1.0)
    assert a == M.ConfigChange({"color_scheme": "classification"})
    (a,) = map_event(ev("h"), defaults(), 1.0)
    assert a == M.ConfigChange({"hidden_mesh": False})
    (a,) = map_event(ev("2"), defaults(), 1.0)
    assert a.values["color_scheme"] == "classification"


def test_controller_and_unknown():
    (a,) = map_event(M.InputEvent("hmd", "axis", "trackpad", [0.5, -1.0]), defaults(), 4.0)
    assert a.translate == [2.0, -4.0, 0.0]
    assert map_event(ev("F13"), defaults(), 1.0) == []


def test_escape_asks_for_shutdown():
    (a,) = map_event(ev("escape"), defaults(), 1.0)
    assert a == M.ShutdownAsked("keyboard")


def test_trigger_and_m_pick_and_carry_a_controller_ray():
    (a,) = map_event(M.InputEvent("hmd", "button", "trigger", [1.0]), defaults(), 1.0)
    assert a.name == "pick" and "ray" not in a.args
    (a,) = map_event(M.InputEvent("hmd", "button", "33", [1.0, 1, 2, 3, 0, 0, -1]), defaults(), 1.0)
    assert a.name == "pick" and a.args["ray"] == [1.0, 2.0, 3.0, 0.0, 0.0, -1.0]  # OpenVR's trigger id
    (a,) = map_event(ev("m"), defaults(), 1.0)
    assert a.name == "pick"
    assert map_event(M.InputEvent("hmd", "button", "trigger", [0.0]), defaults(), 1.0) == []
    (a,) = map_event(ev("n"), defaults(), 1.0)
    assert a.name == "measure_clear"


def test_grip_turns_drags_and_trackpad_into_transforms():
    (a,) = map_event(M.InputEvent("hmd", "button", "2", [1.0]), defaults(), 1.0)
    assert a == Intent("grip", {"held": True})
    (a,) = map_event(ev("g", value=(0.0,)), defaults(), 1.0)
    assert a == Intent("grip", {"held": False})  # release counts for the grip
    drag = M.InputEvent("mouse", "move", "look", [40.0, -20.0])
    (a,) = map_event(drag, defaults(), 1.0, grip=True)
    assert a.name == "transform" and a.args["rotate_z"] == pytest.approx(10.0) and a.args["scale"] > 1.0
    assert a.args["stream"] is True  # saved throttled, not per event
    (a,) = map_event(drag, defaults(), 1.0, grip=False)
    assert isinstance(a, M.RigMove) and a.yaw == pytest.approx(-8.0)  # without grip: turn as before
    (a,) = map_event(M.InputEvent("hmd", "axis", "trackpad", [1.0, -1.0]), defaults(), 4.0, grip=True)
    assert a.name == "transform" and a.args["rotate_z"] < 0 and a.args["scale"] < 1.0
    (a,) = map_event(ev("]"), defaults(), 1.0)
    assert a.args == {"rotate_z": -15.0}
    (a,) = map_event(ev("-"), defaults(), 1.0)
    assert a.args == {"scale": pytest.approx(0.8)}
    (a,) = map_event(ev("t"), defaults(), 1.0)
    assert a.name == "teleport"


def test_the_desktop_views_mouse_flight_and_view_keys_become_navigation():
    from services.interaction.bindings import NAVIGATION

    cfg = defaults()
    (a,) = map_event(M.InputEvent("mouse", "button", "orbit", [1.0, 10.0, 20.0]), cfg, 1.0)
    assert a == Intent("drag", {"what": "orbit", "held": True, "x": 10.0, "y": 20.0})
    (a,) = map_event(M.InputEvent("mouse", "button", "pan", [0.0, 11.0, 21.0]), cfg, 1.0)
    assert a == Intent("drag", {"what": "pan", "held": False, "x": 11.0, "y": 21.0})  # the release counts
    (a,) = map_event(M.InputEvent("mouse", "drag", "pan", [3.0, -4.0, 13.0, 17.0]), cfg, 1.0)
    assert a == Intent("pan", {"dx": 3.0, "dy": -4.0, "x": 13.0, "y": 17.0})
    (a,) = map_event(M.InputEvent("mouse", "scroll", "zoom", [-2.0, 5.0, 6.0]), cfg, 1.0)
    assert a == Intent("zoom", {"steps": -2.0, "x": 5.0, "y": 6.0})
    (a,) = map_event(M.InputEvent("mouse", "click", "pick", [5.0, 6.0]), cfg, 1.0)
    assert a == Intent("pick", {"source": "mouse", "cursor": [5.0, 6.0]})
    (a,) = map_event(M.InputEvent("keyboard", "fly", "move", [1.0, 1.0, 0.0, 0.011]), cfg, 1.0)
    assert a == Intent("fly", {"move": [1.0, 1.0, 0.0], "seconds": 0.011})
    assert [map_event(ev(k), cfg, 1.0)[0].name for k in ("z", "home", "u")] == ["fit", "fit", "top"]
    assert {"drag", "pan", "zoom", "fly", "fit", "top", "orbit"} <= set(NAVIGATION)
    (a,) = map_event(ev("f1"), cfg, 1.0)
    assert a == M.ConfigChange({"hud": not cfg["hud"]})
    assert map_event(M.InputEvent("mouse", "drag", "orbit", [1.0]), cfg, 1.0) == []  # too short: nothing


def test_the_desktop_bindings_are_in_the_help_and_the_readme():
    import subprocess
    import sys
    from pathlib import Path

    from services.interaction.bindings import DESKTOP_HELP

    root = Path(__file__).resolve().parents[3]
    readme = (root / "README.md").read_text()
    out = subprocess.run(
        [sys.executable, "-m", "services.launcher.cli", "run", "--help"], cwd=root, capture_output=True, text=True
    ).stdout
    for line in DESKTOP_HELP.splitlines():
        assert line in out, f"pcvr run --help lacks {line!r}"
        assert line in readme, f"README lacks {line!r}"
