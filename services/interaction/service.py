"""The interaction service: input events in, actions out.

Inputs are HMD controller and desktop keyboard/mouse events (published by render on
``render_pub``) and events sent through the socket API (``send_input``, relayed by the launcher on
``control``). :func:`map_event` turns one event into zero or more actions, published on
``interaction_pub``: ``navigate`` (render moves the rig), ``set_config`` (the launcher validates and
publishes the change to everyone). The full action set (measure, scale/rotate the cloud, technique
menus) has its own issue; the mapping here is the minimal keyboard/controller binding.
"""
from __future__ import annotations

import zmq

from protocol import config as cfg
from protocol import messages as M
from protocol.transport import drain
from services.launcher.service_base import Service, service_main

MOVE_KEYS = {"w": (0, 1, 0), "s": (0, -1, 0), "a": (-1, 0, 0), "d": (1, 0, 0), "r": (0, 0, 1), "f": (0, 0, -1)}
TURN_KEYS = {"left": 15.0, "right": -15.0, "q": 15.0, "e": -15.0}
TOGGLE_KEYS = {"h": "hidden_mesh", "p": "paraboloids", "l": "edl", "o": "ssao", "i": "fill", "b": "blur",
               "v": "reverse_painter", "x": "single_pass_stereo"}
SCHEME_KEYS = {str(i + 1): s for i, s in enumerate(cfg.COLOR_SCHEMES)}


def map_event(ev: M.InputEvent, config: dict, step: float) -> list[M.Action]:
    """Pure mapping from one input event to actions (pressed keys and buttons only)."""
    pressed = not ev.value or float(ev.value[0]) > 0.5
    code = ev.code.lower()
    if ev.kind in ("key", "button") and not pressed:
        return []
    if ev.kind == "key":
        if code in MOVE_KEYS:
            return [M.Action("navigate", {"translate": [c * step for c in MOVE_KEYS[code]]})]
        if code in TURN_KEYS:
            return [M.Action("navigate", {"yaw": TURN_KEYS[code]})]
        if code in TOGGLE_KEYS:
            k = TOGGLE_KEYS[code]
            return [M.Action("set_config", {"values": {k: not bool(config.get(k))}})]
        if code == "c":
            schemes = cfg.COLOR_SCHEMES
            nxt = schemes[(schemes.index(config.get("color_scheme", "rgb")) + 1) % len(schemes)]
            return [M.Action("set_config", {"values": {"color_scheme": nxt}})]
        if code in SCHEME_KEYS:
            return [M.Action("set_config", {"values": {"color_scheme": SCHEME_KEYS[code]}})]
        if code == "0":
            return [M.Action("navigate", {"reset": True})]
        if code in ("escape", "quit"):
            return [M.Action("shutdown", {"source": ev.source})]
    elif ev.kind == "button" and code in ("trigger", "menu"):
        return [M.Action("cycle_config" if code == "menu" else "measure_point", {"source": ev.source})]
    elif ev.kind == "axis" and code == "trackpad" and len(ev.value) >= 2:
        return [M.Action("navigate", {"translate": [float(ev.value[0]) * step, float(ev.value[1]) * step, 0.0]})]
    elif ev.kind == "move" and code == "look" and len(ev.value) >= 2:
        return [M.Action("navigate", {"yaw": -float(ev.value[0]) * 0.2})]
    return []


class Interaction(Service):
    name = "interaction"

    def __init__(self, run_dir: str):
        super().__init__(run_dir)
        self.events = self.socket(zmq.SUB, connect="render_pub", subscribe=(M.InputEvent.TYPE,))
        self.control.setsockopt(zmq.SUBSCRIBE, M.InputEvent.TYPE.encode())
        self.pub = self.socket(zmq.PUB, bind="interaction_pub")
        lo, hi = self.info.scene.get("bbox_min", [0, 0, 0]), self.info.scene.get("bbox_max", [50, 50, 0])
        self.step = max(0.5, 0.02 * max(h - l for l, h in zip(lo, hi)))
        self.counts = {"events": 0, "actions": 0}

    def handle(self, env) -> None:
        ev = M.decode(env)
        if not isinstance(ev, M.InputEvent):
            return
        self.counts["events"] += 1
        for action in map_event(ev, self.config, self.step):
            self.send(self.pub, action)
            self.counts["actions"] += 1
            self.log.info("%s %s %s -> %s %s", ev.source, ev.kind, ev.code, action.name, action.args)

    def run(self) -> None:
        poller = zmq.Poller()
        poller.register(self.events, zmq.POLLIN)
        poller.register(self.control, zmq.POLLIN)
        while not self.stopping:
            # control carries config/stop for the base class and relayed API input events
            for env in drain(self.control):
                if env.type == M.InputEvent.TYPE:
                    self.handle(env)
                else:
                    self._control_env(env)
            for env in drain(self.events):
                self.handle(env)
            self.beat(f"listening: {self.counts['events']} events, {self.counts['actions']} actions", dict(self.counts))
            poller.poll(50)

    def _control_env(self, env) -> None:
        msg = M.decode(env)
        if isinstance(msg, M.Config):
            self.config.update(cfg.validate({k: v for k, v in msg.values.items() if k in cfg.BY_NAME}))
        elif isinstance(msg, M.Stop) and msg.target in ("*", self.name):
            self.stopping = True


if __name__ == "__main__":
    raise SystemExit(service_main(Interaction))
