"""Which resolve the compute point path runs each frame: over the tiles its points flagged, or
fullscreen, by how much of the image the tiles covered when last measured.

Why measured: flagging costs the point pass a store per point and eye (on llvmpipe 10-15 % of
it), and the tiled resolve spares the fullscreen pass's cost outside the flagged tiles; which is
cheaper depends on how much of the image the points cover, which only the GPU knows. The tiled
resolve counts the pixels it draws (an occlusion query, read two frames later, as the frame's
timer is); while the tiles cover more than :data:`TILED_BELOW` of the image the resolve is
fullscreen and the points flag nothing, and every :data:`PROBE_EVERY`-th frame is tiled again
to see whether the view has changed.
"""

from __future__ import annotations

from collections import deque

#: the tiled resolve while its tiles cover less than this fraction of the image: fixed 1 px points
#: (one flag per point and eye: on llvmpipe 4-8 ms of a 20-50 ms point pass, where the fullscreen
#: resolve costs 15 ms), and larger points (a loop over the tiles a point's square touches: 8-17 ms
#: of a 50-80 ms pass; measured even at 27 % covered, 10 ms worse at 43 %)
TILED_BELOW = 0.5
TILED_BELOW_SPLATS = 0.25
#: frames between two tiled measurements while the resolve is fullscreen
PROBE_EVERY = 16
#: frames a query waits before it is read (the GPU may run behind; reading sooner would wait)
LAG = 2


class ResolveChoice:
    def __init__(self, tiled_below: float = TILED_BELOW, probe_every: int = PROBE_EVERY):
        self.tiled_below = tiled_below
        self.probe_every = probe_every
        #: fraction of the image the tiles covered when last measured (None: not yet)
        self.covered: float | None = None
        self._frame = 0
        self._since_probe = 0
        self._pending: deque = deque()  # (frame, query, pixels) of tiled frames not read yet

    @property
    def slot(self) -> int:
        """Which of LAG + 1 queries this frame's may use: each is read before it comes round again."""
        return self._frame % (LAG + 1)

    def tiled(self) -> bool:
        """Whether this frame's resolve is tiled (measured until a measurement says otherwise)."""
        if self.covered is None or self.covered < self.tiled_below:
            return True
        return self._since_probe >= self.probe_every

    def frame_done(self, query, pixels: int) -> None:
        """After a frame: ``query`` (an occlusion query around a tiled resolve, or None for a
        fullscreen one) and the image's pixels; reads the queries old enough."""
        if query is not None:
            self._pending.append((self._frame, query, pixels))
            self._since_probe = 0
        else:
            self._since_probe += 1
        while self._pending and self._frame - self._pending[0][0] >= LAG:
            _, q, px = self._pending.popleft()
            self.record(q.samples, px)
        self._frame += 1

    def record(self, samples: int, pixels: int) -> None:
        self.covered = samples / max(pixels, 1)
