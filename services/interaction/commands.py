"""The API requests the interaction service answers (``measure_*``, ``transform``, ``navigate``):
a ``command`` from the launcher in, a ``command_reply`` out.

Why the launcher relays them instead of answering: the picked points, the measurements and the
model matrices live here, next to the memory-mapped datasets, and render's 90 Hz loop must never
wait for a pick. A bad argument is the caller's error, not the service's: it becomes the reply's
``error`` and the service goes on. A mix-in of :class:`services.interaction.service.Interaction`,
which holds the pickers (:class:`~services.interaction.measuring.Measuring`), the movers
(:class:`~services.interaction.cloud_moves.CloudMoves`), ``state``, ``counts`` and ``reply``.
"""
from __future__ import annotations

import numpy as np

from protocol import messages as M


class ApiCommands:
    def command(self, env, cmd: M.Command) -> None:
        a = cmd.args
        try:
            if cmd.name == "measure_pick":
                out = self.pick_point(a.get("xyz"), a.get("cloud"), a.get("frame") or "world", a.get("radius"),
                                      a.get("scope") or "all")
            elif cmd.name == "measure_ray":
                out = self.pick_ray(a.get("origin"), a.get("direction"), a.get("frame") or "scene", a.get("radius"),
                                    a.get("radius_px"), a.get("scope") or "resident", a.get("cloud"), how="api ray")
            elif cmd.name == "measure_distance":
                out = self.measure(a.get("a"), a.get("b"))
            elif cmd.name == "measure_list":
                out = {"points": list(self.state.points.values()), "measurements": list(self.state.list),
                       "pending": self.state.pending}
            elif cmd.name == "measure_clear":
                out = {"cleared": self.state.clear()}
                self.counts["measurements"] = 0
            elif cmd.name == "transform":
                out = self.transform(a.get("cloud", 0), a.get("scale"), a.get("rotate_z"), a.get("pivot"),
                                     bool(a.get("reset")), a.get("matrix"))
            elif cmd.name == "navigate":
                out = self.navigate(a.get("translate"), a.get("yaw"), a.get("teleport"), bool(a.get("reset")))
            else:
                raise ValueError(f"interaction has no command {cmd.name!r}.")
        except (ValueError, TypeError, KeyError, np.linalg.LinAlgError) as exc:
            self.reply(env, cmd.name, error=str(exc) or exc.__class__.__name__)
            return
        self.reply(env, cmd.name, out)
