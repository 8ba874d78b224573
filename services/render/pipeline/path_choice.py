"""``point_path auto``: which point path is faster here, timed on the first frames that draw points.

Why measured rather than assumed: on llvmpipe the compute rasterizer is several times faster than
GL_POINTS (an atomic on a CPU core is cheap, the fixed-function point setup is not), while a GPU's
fixed-function points may win at large splats; the answer depends on the driver, the resolution
and the point sizes, so the pipeline times both on the scene it is drawing. The frames of the two
paths alternate (a scene that is still loading then grows under both alike), each timed from an
idle GPU to the finished frame, the first of each path (compile, first touch) not counted; the
median of ``rounds`` frames per path decides, and the choice holds until the config changes or
the frames draw ``regrow`` times the points it was made at (a run decides on its first frames,
while few nodes are resident, where a frame's fixed costs weigh most).
"""

from __future__ import annotations

import numpy as np

PATHS = ("gl_points", "compute")


class PathChoice:
    def __init__(
        self, rounds: int = 3, warmup: int = 1, only: str | None = None, reason: str = "", regrow: float = 4.0
    ):
        self.rounds = int(rounds)
        self.warmup = int(warmup)
        self.regrow = float(regrow)
        self.fixed = only is not None  # configured (or forced): never timed
        self._start()
        self.chosen: str | None = only
        self.reason = reason  # why, once chosen
        self.points = 0  # the points of the frame that decided

    def _start(self) -> None:
        self.frames = {p: 0 for p in PATHS}  # frames drawn with points, warm-up included
        self.ms: dict[str, list[float]] = {p: [] for p in PATHS}
        self.chosen = None

    def seen(self, points: int) -> bool:
        """A frame drew ``points``; True when that many more than the choice was made at starts
        the timing again."""
        if self.fixed or self.chosen is None or points <= self.regrow * max(self.points, 1):
            return False
        self._start()
        return True

    @property
    def measuring(self) -> bool:
        return self.chosen is None

    def next_path(self) -> str:
        """The path of the next frame: the chosen one, or while measuring the one behind."""
        if self.chosen is not None:
            return self.chosen
        return min(PATHS, key=lambda p: self.frames[p])  # ties: gl_points first

    def record(self, path: str, ms: float, points: int) -> bool:
        """One measured frame of ``path``; True when this frame made the choice."""
        if self.chosen is not None or points <= 0:  # an empty frame says nothing about the paths
            return False
        self.frames[path] += 1
        if self.frames[path] > self.warmup:
            self.ms[path].append(float(ms))
        if all(len(v) >= self.rounds for v in self.ms.values()):
            med = {p: float(np.median(v)) for p, v in self.ms.items()}
            self.chosen = min(PATHS, key=lambda p: med[p])
            self.points = int(points)
            other = PATHS[1 - PATHS.index(self.chosen)]
            self.reason = (
                f"{self.chosen} {med[self.chosen]:.1f} ms vs {other} {med[other]:.1f} ms per frame "
                f"(median of {self.rounds}, {points} points): {med[other] / max(med[self.chosen], 1e-9):.2f}x"
            )
            return True
        return False

    def report(self) -> dict:
        """What ``pcvr api status`` shows (render's counters): the path, and the figures behind it."""
        med = {f"{p}_ms": (round(float(np.median(v)), 2) if v else None) for p, v in self.ms.items()}
        return {"point_path": self.chosen or "measuring", **med, "point_path_reason": self.reason}
