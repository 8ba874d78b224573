"""The dynamic point budget (paper, 3.1): hold the target frame rate by resizing the budget.

Why this shape. The goal is the frame time of the target frame rate, held: the median frame
time on the setpoint. Two rules do it, one for each kind of error.

The setpoint keeps ``headroom`` to the frame's deadline, not to the target. A frame is shown at
the first vsync after it ends (``vsync_ms``, the display's refresh period from render's frame
stats), so the deadline of a frame of the target's length is that vsync: the target itself when
it is a whole number of refresh periods (90, 45, 30 fps on a 90 Hz headset), later when it is
not. The setpoint is the target, but never within ``headroom`` of the deadline: a target that
lies on a vsync is held 3 % under it, so that where frame times scatter by 1-2 % (a GPU) almost
no frame misses its vsync; one that lies between vsyncs has that margin already and is held
itself. Holding every target 3 % under itself spent 3 of the 5 % the hold may be off by on a
margin the display did not need (``pcvr bench lod --hold --targets``: the held medians sat -3 to
-9 % under targets between vsyncs). Without a known refresh period (``vsync_ms`` 0) the target is
the deadline.

Noise is held by a quantile tracker. Every frame over the setpoint lowers the budget by
``track_step * (1 - share)``, every frame under it raises the budget by ``track_step * share``;
the budget stops moving when a ``share`` of the frames are over, i.e. when the ``1 - share``
quantile of the frame time sits on the setpoint. It
reads only whether a frame was over, never by how much, so the frames that other processes slow
by 1.3-2x on a shared machine count as one late frame each and cannot drag the budget down. The
rule that cuts for late frames by their lateness holds the median 10-25 % below the target
whenever a tenth to a third of the frames are slowed (``pcvr bench lod --hold --targets``, and
the same in :mod:`services.lod.simulated` with ``contention``). Far from the
setpoint (``far``: the same quantile of the last ``window`` frames more than 10 % off, on the side
this frame is on) a proportional step on top brings it there in tens of frames instead of hundreds.

Which quantile (``share``) depends on the target. Between vsyncs it is the median (``late_share``
one half): the frame rate over time is what such a target asks for, and a frame a little late is
shown at the same vsync as one a little early. On a vsync (the target a whole number of refresh
periods: 90, 45, 30, 22.5 fps on a 90 Hz headset, the targets a headset user sets) a frame late
by any amount is shown a whole refresh period late, so the tracker holds ``on_time_share`` (a
tenth) of the frames over the setpoint, nine in ten on time. Where frames scatter by 1-2 % (a GPU)
the two quantiles are 2 % apart. On the two-core machine (90th / 50th percentile 1.3) holding the
median on a vsync target showed 24-40 % of frames at the target rate, this rule 84-87 % (``pcvr
bench lod --hold``); the median then sits under the target by the frames' scatter.

A change of cost is cut at once. A frame never slows by chance for ``confirm_late`` frames in a
row by more than ``step_late``: when the least of the last ``confirm_late`` frames is that late,
the cost has changed (a technique switched on, a dense view), and the budget is cut by the square
of the ratio that would have put that least frame on the setpoint, because the frame's fixed costs
(post-processing, submit) do not shrink with the budget and a proportional cut would leave it
late. After a cut the controller waits ``cooldown_frames``: the frames already in flight were
rendered with the old budget, and cutting again for them would overshoot (frame times lag the
budget by the pipeline's depth).

A cut may be undone fast. On a shared machine another process's burst of work slows several
frames in a row (at a tenth of a second a frame, four frames are one burst), which looks like a
change of cost and is cut for. When the frames come back far under the setpoint, the far step may
raise the budget by up to ``max_restore_step`` a frame instead of ``max_step_up``, but only up to
the budget the cut began from: that budget held the setpoint before, so going back to it is
safe as fast as the frames show headroom, and beyond it the usual pace holds. At the usual pace a
halved budget took 15-70 frames to come back, and bursts every few seconds held the median 6-10 %
under the target (:mod:`services.lod.simulated` with ``contention_frames``; the live sweep on the
two-core machine).

The trim removes what is left. The rules above are not symmetric: cuts for a change of cost
are made at once and undone over frames, and raises wait for loading (anti-windup, below), so
where other processes slow runs of frames the median settles a few percent under the setpoint
(-2 % in :mod:`services.lod.simulated` with a third of the frames slowed in runs of four; -5 to
-9 % in the live sweep on the two-core machine). Every ``trim_every`` frames the median of the
last ``trim_frames`` is compared with the setpoint, and ``trim_gain`` of the difference goes into
``trim``, the fraction above the setpoint that the tracker and the far step aim at. It is
integral action, bounded to [0, ``trim_max``] (it only ever makes up for a median held low), and
it never aims within ``headroom`` of the deadline: a target on a vsync keeps its margin, so the
trim is 0 there and frames stay on time rather than on the target (without a known refresh
period the target is the deadline, so the same). It is updated only where the budget moves the
frame time: not at the floor, while the budget limits what is drawn, and within ``far`` of the
setpoint (a budget still on its way does not wind it up). Where frames do not scatter (a GPU)
the rules hold the median already and the trim stays 0.

Anti-windup: when ``points_drawn`` is passed and the selection did not use the budget (the scene
had less to offer), the budget is not raised, so turning towards a dense region does not start
from a budget far above what the GPU can draw. A caller that knows more passes ``saturated``
instead: whether the budget limited the frame (the selection left nodes out for it) *and* the
frame drew that selection (loading had caught up). That is exact where the fraction is not: the
selection fills new nodes only up to its hysteresis band (95 %), so with nodes that are a few
percent of the budget, "drawn < 90 % of the budget" can hold at every budget and the budget
never rises (the running system at llvmpipe's budgets of 20-100k points does this).

The floor comes from the scene, not from a constant: each update may pass ``floor``, the points of
the roots in view (:attr:`~services.lod.types.SelectionStats.points_floor`), the fewest points
that still draw every cloud in view. The budget never goes below it (a cloud in view never
vanishes to hold a frame rate) and may go down to it, however slow the machine or dear the
technique; a constant floor pins the budget above what a slow machine can
draw in a frame and leaves the target out of reach. ``min_budget`` is only the absolute lower
bound (1 point: a budget of 0 would draw nothing at all when nothing is in view yet).

Out of reach. The state says why the frame time is not on the target (``limit``): ``floor``
when the budget sits at the scene's floor and frames are still late (the target is faster than
this machine draws the roots plus its fixed costs), ``max_budget`` when the budget is at its
ceiling and frames are early, ``scene`` when everything in view is drawn and frames are early
(the view has nothing more to offer; the target is met, not held). ``limit_reason`` is that in one
sentence, for ``pcvr api status``.

``enabled = False`` freezes the budget (the paper disables it for its measurements); the frame
time statistics keep updating so the stats stay truthful.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from typing import Any


class BudgetController:
    """``update(frame_ms) -> budget`` once per frame; ``state()`` goes into the frame stats."""

    def __init__(
        self,
        target_fps: float = 90.0,
        min_budget: int = 1,
        max_budget: int = 100_000_000,
        initial_budget: int = 3_000_000,
        enabled: bool = True,
        *,
        headroom: float = 0.03,
        gain: float = 0.5,
        max_step_up: float = 0.05,
        max_step_down: float = 0.05,
        min_cut: float = 0.5,
        smoothing: float = 0.3,
        cooldown_frames: int = 2,
        used_fraction: float = 0.9,
        step_late: float = 0.1,
        confirm_late: int = 4,
        window: int = 9,
        late_share: float = 0.5,
        on_time_share: float = 0.1,
        track_step: float = 0.02,
        far: float = 0.10,
        max_restore_step: float = 0.15,
        vsync_ms: float = 0.0,
        trim_frames: int = 60,
        trim_every: int = 15,
        trim_gain: float = 0.25,
        trim_max: float = 0.10,
    ):
        if target_fps <= 0:
            raise ValueError("target_fps must be positive")
        if not 0 < min_budget <= max_budget:
            raise ValueError("need 0 < min_budget <= max_budget")
        self.target_fps = float(target_fps)
        self.min_budget = int(min_budget)
        self.max_budget = int(max_budget)
        self.enabled = bool(enabled)
        self.headroom = float(headroom)
        self.gain = float(gain)
        self.max_step_up = float(max_step_up)
        self.max_step_down = float(max_step_down)
        self.min_cut = float(min_cut)
        self.smoothing = float(smoothing)
        self.cooldown_frames = int(cooldown_frames)
        self.used_fraction = float(used_fraction)
        self.step_late = float(step_late)
        self.confirm_late = max(1, int(confirm_late))
        if not 0.0 < late_share < 1.0:
            raise ValueError("late_share must lie between 0 and 1")
        if not 0.0 < on_time_share < 1.0:
            raise ValueError("on_time_share must lie between 0 and 1")
        self.late_share = float(late_share)
        self.on_time_share = float(on_time_share)
        self.track_step = float(track_step)
        self.far = float(far)
        self.max_restore_step = float(max_restore_step)
        self.vsync_ms = float(vsync_ms)  # the display's refresh period (0: unknown); see the module doc
        self.trim_every = max(1, int(trim_every))
        self.trim_gain = float(trim_gain)
        self.trim_max = float(trim_max)
        self.trim = 0.0  # the tracker aims this fraction above the setpoint (module doc: the trim)
        self._held: deque[float] = deque(maxlen=max(1, int(trim_frames)))
        self._before_cut: float | None = None  # the budget the last cuts started from (restore)
        self._recent: deque[float] = deque(maxlen=self.confirm_late)
        self._window: deque[float] = deque(maxlen=max(1, int(window)))
        self.floor = 0  # the scene's floor: points of the roots in view (update's ``floor``)
        self._budget = float(self._clamp(initial_budget))
        self._ema: float | None = None
        self._slow_ms: float | None = None  # a slower average that cuts do not reset (the limit)
        self._saturated = True
        self._cooldown = 0
        self.last_frame_ms: float | None = None
        self.frames = 0
        self.late_frames = 0
        self.cuts = 0
        self.ignored_frames = 0  # frame times that were not finite positive numbers

    @classmethod
    def from_config(cls, config: Mapping[str, Any], **kw) -> BudgetController:
        """From the ``budget``, ``dynamic_budget`` and ``target_fps`` keys of :mod:`protocol.config`."""
        budget = int(config["budget"])
        kw.setdefault("initial_budget", budget)
        kw.setdefault("max_budget", max(100_000_000, budget))
        return cls(target_fps=float(config["target_fps"]), enabled=bool(config["dynamic_budget"]), **kw)

    @property
    def target_ms(self) -> float:
        return 1000.0 / self.target_fps

    @property
    def deadline_ms(self) -> float:
        """The vsync at which a frame of the target's length is shown (module doc)."""
        target, period = self.target_ms, self.vsync_ms
        if not (math.isfinite(period) and period > 0.0):
            return target
        return math.ceil(target / period - 1e-3) * period  # 1e-3: 22.5 fps lies on 90 Hz's 4th vsync, not its 5th

    @property
    def on_vsync(self) -> bool:
        """Whether the target is a whole number of refresh periods (module doc: which quantile)."""
        period = self.vsync_ms
        if not (math.isfinite(period) and period > 0.0):
            return False
        periods = self.target_ms / period
        return round(periods) >= 1 and abs(periods - round(periods)) < 1e-3

    @property
    def share(self) -> float:
        """The share of frames the tracker holds over the setpoint (module doc: which quantile)."""
        return self.on_time_share if self.on_vsync else self.late_share

    @property
    def setpoint_ms(self) -> float:
        return min(self.target_ms, self.deadline_ms * (1.0 - self.headroom))

    @property
    def budget(self) -> int:
        return int(self._budget)

    def set_budget(self, points: int) -> None:
        """Force the budget (e.g. the user set ``budget`` while the controller is off)."""
        self._budget = float(self._clamp(points))

    def set_target_fps(self, fps: float) -> None:
        if fps <= 0:
            raise ValueError("target_fps must be positive")
        self.target_fps = float(fps)
        self._ema = None

    @property
    def lowest(self) -> int:
        """The least budget now: the scene's floor (within the absolute limits)."""
        return min(max(self.min_budget, self.floor), self.max_budget)

    def _clamp(self, b: float) -> float:
        return min(max(float(b), self.lowest), self.max_budget)

    def update(
        self,
        frame_ms: float,
        points_drawn: int | None = None,
        *,
        saturated: bool | None = None,
        floor: int | None = None,
    ) -> int:
        """Feed the last frame's time (ms); returns the budget for the next selection.

        ``floor`` (when given): the scene's floor now, the points of the roots in view; the
        budget is raised to it at once and never cut below it (kept from the last call if None).

        ``saturated`` (when given, it replaces the ``points_drawn`` test): False = the frame was
        not limited by the budget, so headroom does not raise it; cuts are never blocked.

        A frame time that is not a finite positive number (NaN, inf, 0, negative: a broken timer
        query, a clock step) is ignored: the budget stays, and no statistic takes it in (one NaN
        in the average would stick there and break every later update)."""
        try:
            frame_ms = float(frame_ms)
        except (TypeError, ValueError):
            return self.budget
        if floor is not None:
            self.floor = max(0, int(floor))
            if self.enabled:
                self._budget = self._clamp(self._budget)
        if not (math.isfinite(frame_ms) and frame_ms > 0.0):
            self.ignored_frames += 1
            return self.budget
        self.frames += 1
        self.last_frame_ms = frame_ms
        late = frame_ms > self.target_ms
        self.late_frames += late
        self._ema = frame_ms if self._ema is None else self._ema + self.smoothing * (frame_ms - self._ema)
        self._slow_ms = frame_ms if self._slow_ms is None else self._slow_ms + 0.1 * (frame_ms - self._slow_ms)
        if saturated is None:
            saturated = points_drawn is None or points_drawn >= self.used_fraction * self._budget
        self._saturated = bool(saturated)
        if not self.enabled:
            return self.budget
        self._held.append(frame_ms)
        if self.frames % self.trim_every == 0:
            self._retrim()
        if self._cooldown > 0:
            self._cooldown -= 1
            if self._cooldown == 0:
                self._restart()  # from frames drawn with the new budget
            return self.budget
        self._recent.append(frame_ms)
        self._window.append(frame_ms)
        least = min(self._recent)
        if len(self._recent) == self.confirm_late and least > self.target_ms * (1.0 + self.step_late):
            ratio = self.setpoint_ms / least
            self._before_cut = max(self._before_cut or 0.0, self._budget)
            self._budget = self._clamp(self._budget * max(self.min_cut, ratio * ratio))
            self._cooldown = self.cooldown_frames
            self.cuts += 1
            self._restart()
            return self.budget
        aim = self.setpoint_ms * (1.0 + self.trim)
        over = frame_ms > aim
        share = self.share
        step = -self.track_step * (1.0 - share) if over else self.track_step * share
        w = sorted(self._window)
        err = (aim - w[min(len(w) - 1, int(len(w) * (1.0 - share)))]) / aim
        if len(w) >= min(5, self._window.maxlen) and abs(err) > self.far and (err < 0) == over:
            step += self.gain * (err - math.copysign(self.far, err))
        restoring = self._before_cut is not None and self._budget < self._before_cut
        step = min(max(step, -self.max_step_down), self.max_restore_step if restoring else self.max_step_up)
        if step > 0 and not saturated:
            step = 0.0
        budget = self._budget * (1.0 + step)
        if restoring and step > self.max_step_up:
            budget = min(budget, self._before_cut)  # the fast way back ends where the cut began
        if self._before_cut is not None and budget >= self._before_cut:
            self._before_cut = None
        self._budget = self._clamp(budget)
        return self.budget

    def _retrim(self) -> None:
        """Integral action on the held median (module doc: the trim), where the budget moves it:
        not at the floor, and only while the budget limits what is drawn."""
        if len(self._held) < self._held.maxlen or not self._saturated or self._budget <= self.lowest:
            return
        err = (self.setpoint_ms - sorted(self._held)[len(self._held) // 2]) / self.setpoint_ms
        if abs(err) <= self.far:  # farther off, the budget is still on its way (the far step's work)
            ceiling = min(self.trim_max, self.deadline_ms * (1.0 - self.headroom) / self.setpoint_ms - 1.0)
            self.trim = min(max(self.trim + self.trim_gain * err, 0.0), max(ceiling, 0.0))

    def _restart(self) -> None:
        self._ema = None
        self._recent.clear()
        self._window.clear()

    def limit(self) -> tuple[str, str]:
        """(``limit``, ``limit_reason``): what keeps the frame time off the target, if anything."""
        ms = self._slow_ms
        if not self.enabled or ms is None:
            return "", ""
        if ms > self.target_ms and self.budget <= self.lowest:
            return "floor", (
                f"target {self.target_fps:g} fps ({self.target_ms:.1f} ms) is out of reach: frames take "
                f"{ms:.1f} ms at the budget's floor, {self.lowest} points (the roots of the clouds in view)"
            )
        if ms < self.setpoint_ms * 0.95 and self.budget >= self.max_budget:
            return "max_budget", (
                f"frames take {ms:.1f} ms at the largest budget, {self.max_budget} points: "
                f"faster than the target {self.target_ms:.1f} ms"
            )
        if ms < self.setpoint_ms * 0.95 and not self._saturated:
            return "scene", (
                f"everything in view is drawn and frames take {ms:.1f} ms: the view has less to draw than "
                f"the target {self.target_ms:.1f} ms allows"
            )
        return "", ""

    def state(self) -> dict[str, Any]:
        limit, reason = self.limit()
        return {
            "budget": self.budget,
            "enabled": self.enabled,
            "target_fps": self.target_fps,
            "target_ms": self.target_ms,
            "setpoint_ms": self.setpoint_ms,
            "trim": self.trim,
            "share": self.share,
            "frame_ms": self.last_frame_ms,
            "frame_ms_avg": self._ema,
            "frames": self.frames,
            "late_frames": self.late_frames,
            "cuts": self.cuts,
            "ignored_frames": self.ignored_frames,
            "floor": self.lowest,
            "limit": limit,
            "limit_reason": reason,
        }
