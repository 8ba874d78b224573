"""Input events -> actions: the minimal bindings."""
from protocol import messages as M
from protocol.config import defaults
from services.interaction.service import map_event


def ev(code, kind="key", value=(1.0,)):
    return M.InputEvent("keyboard", kind, code, list(value))


def test_movement_and_turning():
    (a,) = map_event(ev("w"), defaults(), 2.0)
    assert a.name == "navigate" and a.args["translate"] == [0, 2.0, 0]
    (a,) = map_event(ev("left"), defaults(), 2.0)
    assert a.args == {"yaw": 15.0}
    assert map_event(ev("w", value=(0.0,)), defaults(), 2.0) == []        # key release


def test_config_actions():
    (a,) = map_event(ev("c"), defaults(), 1.0)
    assert a == M.Action("set_config", {"values": {"color_scheme": "classification"}})
    (a,) = map_event(ev("h"), defaults(), 1.0)
    assert a.args == {"values": {"hidden_mesh": False}}
    (a,) = map_event(ev("2"), defaults(), 1.0)
    assert a.args["values"]["color_scheme"] == "classification"


def test_controller_and_unknown():
    (a,) = map_event(M.InputEvent("hmd", "axis", "trackpad", [0.5, -1.0]), defaults(), 4.0)
    assert a.args["translate"] == [2.0, -4.0, 0.0]
    assert map_event(ev("F13"), defaults(), 1.0) == []


def test_escape_asks_for_shutdown():
    (a,) = map_event(ev("escape"), defaults(), 1.0)
    assert a.name == "shutdown"
