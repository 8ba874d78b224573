"""The API requests render answers itself (``screenshot``, ``pose_set``, ``path_play``,
``path_state``): a ``command`` from the launcher in, a ``command_reply`` out.

Why render answers them: the eye images and the simulated HMD's pose live in this process. Any
failure is the caller's (a bad argument, a real headset that takes no pose): it becomes the
reply's ``error`` and the frame loop goes on. Setting a pose or a path resets the rig, so the
viewer is exactly where the request says. A mix-in of :class:`services.render.service.Render`,
which holds ``pipe``, ``hmd``, ``rig``, ``path_note``, ``frame`` and ``reply``.
"""
from __future__ import annotations

import time

import numpy as np

from protocol import messages as M


class RenderCommands:
    def command(self, env, cmd: M.Command) -> None:
        try:
            if cmd.name == "screenshot":
                eye = {"left": 0, "right": 1}.get(str(cmd.args.get("eye", "left")), None)
                if eye is None:
                    raise ValueError("eye must be left or right")
                img = self.pipe.read_eye(eye)
                self.reply(env, cmd.name, {"width": img.shape[1], "height": img.shape[0], "rgba": img.tobytes(),
                                           "frame": self.frame})
            elif cmd.name in ("pose_set", "path_play", "path_state") and not hasattr(self.hmd, "set_pose"):
                raise ValueError(f"the {self.info.hmd} HMD takes its poses from the headset")
            elif cmd.name == "pose_set":
                self.rig = np.eye(4)
                self.path_note = None
                self.reply(env, cmd.name, self.hmd.set_pose(cmd.args["position"], cmd.args.get("yaw", 0.0),
                                                            cmd.args.get("pitch", 0.0)))
            elif cmd.name == "path_play":
                self.rig = np.eye(4)
                spec, speed, loop = cmd.args.get("path", "orbit"), cmd.args.get("speed", 1.0), cmd.args.get("loop", True)
                self.reply(env, cmd.name, self.hmd.play_path(spec, speed, loop))
                self.path_note = {"spec": str(spec), "speed": float(speed), "loop": bool(loop), "t0_wall": time.time()}
            elif cmd.name == "path_state":
                self.reply(env, cmd.name, self.hmd.path_state())
            else:
                raise ValueError(f"render has no command {cmd.name!r}")
        except Exception as exc:
            self.reply(env, cmd.name, error=str(exc) or exc.__class__.__name__)
