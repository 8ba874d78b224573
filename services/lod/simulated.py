"""A simulated renderer for the budget controller: frame time a known function of points drawn.

``frame_ms = base_ms + ns_per_point * drawn * 1e-6``, times Gaussian jitter, where ``drawn`` is
the budget of ``latency`` frames ago capped by what the scene offers. It exists so the
controller's hold (fraction of frames near the target, settle time, recovery after a step change
of the per-point cost, e.g. a post-processing pass switched on) is measured and tested without a
GPU; the frame-time hold in the running system is measured by the runtime's benchmark.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from services.lod.budget import BudgetController


class SimulatedRenderer:
    def __init__(
        self,
        base_ms: float = 2.0,
        ns_per_point: float = 3.0,
        jitter: float = 0.015,
        latency: int = 1,
        scene_points: int = 10**12,
        seed: int = 0,
        contention: float = 0.0,
        contention_frames: float = 1.0,
    ):
        """``contention``: about the fraction of frames that other processes slow down by 1.3-2x (a
        shared machine: the two-core machine of the benchmarks shows 10-20 %), in runs of
        ``contention_frames`` frames on average (another process's burst of work outlasts a frame
        when frames take a tenth of a second)."""
        self.base_ms = float(base_ms)
        self.ns_per_point = float(ns_per_point)
        self.jitter = float(jitter)
        self.scene_points = int(scene_points)
        self.contention = float(contention)
        self.contention_frames = max(1.0, float(contention_frames))
        self._slowed = 0  # frames left in this run of slowed frames
        self.saturated = True  # whether the last frame drew its whole budget (lod's ``saturated``)
        self._rng = np.random.default_rng(seed)
        self._pipe: deque[int] = deque([0] * max(0, int(latency)))

    def frame(self, budget: int) -> tuple[float, int]:
        """Submit this frame's budget; returns (frame_ms, points drawn) of the frame that completes."""
        self._pipe.append(int(budget))
        submitted = self._pipe.popleft()
        drawn = min(submitted, self.scene_points)
        self.saturated = submitted <= self.scene_points  # the budget, not the scene, limited it
        ms = (self.base_ms + self.ns_per_point * drawn * 1e-6) * (1.0 + self.jitter * self._rng.standard_normal())
        if not self._slowed and self.contention and self._rng.random() < self.contention / self.contention_frames:
            self._slowed = int(self._rng.geometric(1.0 / self.contention_frames)) if self.contention_frames > 1 else 1
        if self._slowed:
            self._slowed -= 1
            ms *= self._rng.uniform(1.3, 2.0)
        return max(ms, 0.0), drawn

    def budget_for(self, frame_ms: float) -> float:
        """The point count whose noiseless frame time is ``frame_ms`` (the controller's ideal)."""
        return max(frame_ms - self.base_ms, 0.0) / (self.ns_per_point * 1e-6)


@dataclass(frozen=True, eq=False)
class HoldResult:
    frame_ms: np.ndarray
    budget: np.ndarray
    target_ms: float
    step_at: int | None
    within_5pct: float  # fraction of all frames within +-5 % of the target frame time
    within_5pct_settled: float  # the same over frames after each phase settled
    late_fraction: float  # frames over the target frame time
    settle_frames: int  # frames until the hold settled, from the start
    resettle_frames: int | None  # frames until it settled again after the step change

    def summary(self) -> dict:
        return {
            "within_5pct": self.within_5pct,
            "within_5pct_settled": self.within_5pct_settled,
            "late_fraction": self.late_fraction,
            "settle_frames": self.settle_frames,
            "resettle_frames": self.resettle_frames,
            "frames": len(self.frame_ms),
        }


def settle_index(frame_ms: np.ndarray, target_ms: float, window: int = 15, tol: float = 0.05, hold: int = 45) -> int:
    """First frame from which the rolling median (``window`` frames) stays within ``tol`` of the
    target for ``hold`` frames (half a second at 90 Hz), or to the end if that comes sooner.

    A median, so one jittered frame does not count as unsettled; a hold, not "for ever", so a
    noise-triggered cut near the end of a run does not push the settle time to the end.
    len(frame_ms) when it never settles.
    """
    n = len(frame_ms)
    if n < window:
        return n
    med = np.array([np.median(frame_ms[i : i + window]) for i in range(n - window + 1)])
    ok = np.abs(med - target_ms) <= tol * target_ms
    m = len(ok)
    run = np.zeros(m + 1, np.int64)  # run[i]: consecutive good windows from i on
    for i in range(m - 1, -1, -1):
        run[i] = run[i + 1] + 1 if ok[i] else 0
    good = np.flatnonzero(ok & (run[:m] >= np.minimum(hold, m - np.arange(m))))
    return int(good[0]) if len(good) else n


def run_hold(
    controller: BudgetController,
    renderer: SimulatedRenderer,
    frames: int = 1800,
    step_at: int | None = 900,
    step_scale: float = 2.0,
) -> HoldResult:
    """Close the loop for ``frames`` frames; at ``step_at`` the per-point cost is multiplied by
    ``step_scale``. Settling is judged on the rolling median frame time (see :func:`settle_index`)."""
    fms = np.empty(frames)
    bud = np.empty(frames)
    budget = controller.budget
    for i in range(frames):
        if step_at is not None and i == step_at:
            renderer.ns_per_point *= step_scale
        ms, drawn = renderer.frame(budget)
        budget = controller.update(ms, drawn, saturated=renderer.saturated)
        fms[i] = ms
        bud[i] = budget
    t = controller.target_ms
    near = np.abs(fms - t) <= 0.05 * t
    phases = [(0, step_at if step_at is not None else frames)]
    if step_at is not None:
        phases.append((step_at, frames))
    settles = [settle_index(fms[a:b], t) for a, b in phases]
    settled = np.concatenate([near[a + s : b] for (a, b), s in zip(phases, settles)])
    return HoldResult(
        frame_ms=fms,
        budget=bud,
        target_ms=t,
        step_at=step_at,
        within_5pct=float(near.mean()),
        within_5pct_settled=float(settled.mean()) if len(settled) else 0.0,
        late_fraction=float((fms > t).mean()),
        settle_frames=settles[0],
        resettle_frames=settles[1] if step_at is not None else None,
    )
