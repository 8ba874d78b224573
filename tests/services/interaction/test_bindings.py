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
