"""The dynamic budget controller, closed around a renderer whose frame time is known."""

import numpy as np
import pytest

from services.lod.budget import BudgetController
from services.lod.simulated import SimulatedRenderer, run_hold


def _mean_budget(h, a, b):
    return float(np.mean(h.budget[a:b]))


@pytest.mark.parametrize("latency", [0, 1, 2])
def test_converges_on_the_budget_that_holds_the_target(latency):
    c = BudgetController(initial_budget=500_000)
    r = SimulatedRenderer(base_ms=2.0, ns_per_point=3.0, jitter=0.015, latency=latency, seed=latency)
    h = run_hold(c, r, frames=900, step_at=None)
    ideal = r.budget_for(c.setpoint_ms)
    assert h.settle_frames < 60
    assert abs(_mean_budget(h, 300, 900) / ideal - 1.0) < 0.06
    assert h.within_5pct_settled > 0.8
    assert h.late_fraction < 0.1


def test_recovers_after_a_step_change_in_cost_both_ways():
    c = BudgetController(initial_budget=3_000_000)
    r = SimulatedRenderer(jitter=0.015, latency=1, seed=1)
    ideal = r.budget_for(c.setpoint_ms)
    h = run_hold(c, r, frames=1200, step_at=600, step_scale=2.0)  # a costly pass switched on
    assert h.resettle_frames is not None and h.resettle_frames < 60
    assert abs(_mean_budget(h, 800, 1200) / (ideal / 2) - 1.0) < 0.08
    late_after = np.flatnonzero(h.frame_ms[600:] > c.target_ms)
    assert np.sum(late_after < 15) <= 6 and np.all(h.frame_ms[615:650] < 1.1 * c.target_ms)  # cut fast
    h2 = run_hold(c, r, frames=600, step_at=0, step_scale=0.5)  # and switched off again
    assert h2.resettle_frames is not None and h2.resettle_frames < 120
    assert abs(_mean_budget(h2, 300, 600) / ideal - 1.0) < 0.08


def test_a_change_of_cost_is_cut_when_confirmed_noise_only_nudges():
    c = BudgetController(initial_budget=2_000_000, cooldown_frames=0)
    for _ in range(c.confirm_late - 1):  # late frames alone: contention, not a cost change
        assert c.update(2 * c.target_ms) >= 2_000_000 * (1 - c.track_step) ** c.confirm_late
    assert c.update(2 * c.target_ms) <= 1_000_000 + 1  # the confirming one: 2x late, halved at once
    b = c.budget
    assert b < c.update(5.0) <= int(b * 1.05) + 1  # lots of headroom: +5 % at most
    immediate = BudgetController(initial_budget=2_000_000, cooldown_frames=0, confirm_late=1)
    assert immediate.update(2 * immediate.target_ms) <= 1_000_000 + 1  # the paper's rule: every late frame


def test_the_tracker_reads_only_whether_a_frame_was_over_not_by_how_much():
    """A frame slowed 10x by another process moves the budget no more than one just over."""
    a, b = BudgetController(initial_budget=1_000_000), BudgetController(initial_budget=1_000_000)
    for _ in range(2):
        a.update(a.setpoint_ms * 1.01)
        b.update(b.setpoint_ms * 10.0)
    assert a.budget == b.budget < 1_000_000
    before = a.budget
    assert a.update(a.setpoint_ms * 0.9) > before  # and one frame under raises it again


def test_cooldown_ignores_frames_already_in_flight():
    c = BudgetController(initial_budget=2_000_000, cooldown_frames=2, confirm_late=2)
    c.update(15.0)
    b1 = c.update(15.0)
    assert b1 < 1_500_000 and c.update(15.0) == b1 and c.update(15.0) == b1  # the old budget's frames
    assert c.update(15.0) >= 0.98 * b1 and c.update(15.0) < 0.6 * b1  # then two late frames of the new budget


def test_disabled_controller_holds_the_budget_but_reports_frames():
    c = BudgetController(initial_budget=1_234_567, enabled=False)
    for ms in (30.0, 2.0, 11.0):
        assert c.update(ms) == 1_234_567
    st = c.state()
    assert st["budget"] == 1_234_567 and st["frame_ms"] == 11.0 and st["late_frames"] == 1
    assert st["enabled"] is False and st["target_fps"] == 90.0


def test_no_windup_when_the_scene_offers_fewer_points():
    c = BudgetController(initial_budget=1_000_000)
    for _ in range(50):
        c.update(4.0, points_drawn=200_000)
    assert c.budget == 1_000_000
    for _ in range(5):
        c.update(4.0, points_drawn=1_000_000)
    assert c.budget > 1_000_000


def test_limits_and_configuration():
    c = BudgetController(target_fps=120.0, min_budget=50_000, max_budget=60_000, initial_budget=10**9)
    assert c.budget == 60_000 and np.isclose(c.target_ms, 1000 / 120)
    for _ in range(20):
        c.update(100.0)
    assert c.budget == 50_000
    from protocol.config import defaults

    c = BudgetController.from_config(defaults() | {"target_fps": 72.0, "dynamic_budget": False, "budget": 777_000})
    assert (c.target_fps, c.enabled, c.budget) == (72.0, False, 777_000)
    assert BudgetController.from_config(defaults() | {"budget": 5_000}).budget == 5_000
    assert BudgetController.from_config(defaults() | {"budget": 20_000}).lowest == 1  # the scene sets the floor
    assert BudgetController.from_config(defaults() | {"budget": 300_000_000}).budget == 300_000_000
    state = c.state()
    assert {"budget", "frame_ms", "target_fps", "target_ms", "enabled"} <= set(state)
    with pytest.raises(ValueError):
        BudgetController(target_fps=0)


def test_a_different_target_frame_rate_is_held():
    c = BudgetController(target_fps=72.0, initial_budget=1_000_000)
    r = SimulatedRenderer(jitter=0.01, latency=1, seed=3)
    h = run_hold(c, r, frames=600, step_at=None)
    assert np.isclose(h.target_ms, 1000 / 72)
    assert abs(np.median(h.frame_ms[200:]) / c.target_ms - 1.0) < 0.05


@pytest.mark.parametrize(
    ("fps", "deadline_ms", "setpoint_ms"),
    [
        (90.0, 1000 / 90, 0.97 * 1000 / 90),  # on a vsync: 3 % before it
        (22.5, 4000 / 90, 0.97 * 4000 / 90),  # the 4th vsync, however the division rounds
        (30.0, 3000 / 90, 0.97 * 3000 / 90),
        (38.0, 3000 / 90, 1000 / 38),  # between vsyncs, 21 % before the 3rd: the target itself
        (29.8, 4000 / 90, 1000 / 29.8),  # just after the 3rd vsync: the 4th is its deadline
        (30.2, 3000 / 90, 0.97 * 3000 / 90),  # 0.7 % before the 3rd: 3 % before it
        (120.0, 1000 / 90, 1000 / 120),  # faster than the display: the first vsync
    ],
)
def test_the_setpoint_keeps_its_headroom_to_the_vsync_that_shows_the_frame(fps, deadline_ms, setpoint_ms):
    c = BudgetController(target_fps=fps, vsync_ms=1000 / 90)
    assert c.deadline_ms == pytest.approx(deadline_ms) and c.setpoint_ms == pytest.approx(setpoint_ms)
    assert c.state()["setpoint_ms"] == pytest.approx(setpoint_ms)
    for unknown in (0.0, float("nan"), -5.0):  # no refresh period known: the target is the deadline
        c.vsync_ms = unknown
        assert c.deadline_ms == c.target_ms and c.setpoint_ms == pytest.approx(0.97 * 1000 / fps)


def test_a_target_between_vsyncs_is_held_on_itself():
    """The median sits on the target where the display leaves a margin to the next vsync; where
    the target is a vsync, nine in ten frames are under the setpoint 3 % before it."""
    r = SimulatedRenderer(base_ms=17.0, ns_per_point=400.0, jitter=0.05, latency=1, seed=5)
    c = BudgetController(target_fps=38.0, initial_budget=20_000, vsync_ms=1000 / 90)
    h = run_hold(c, r, frames=700, step_at=None)
    assert abs(np.median(h.frame_ms[200:]) / (1000 / 38) - 1.0) < 0.01
    c = BudgetController(target_fps=30.0, initial_budget=20_000, vsync_ms=1000 / 90)
    h = run_hold(c, r, frames=700, step_at=None)
    assert 0.05 < np.mean(h.frame_ms[200:] > 0.97 * 1000 / 30) < 0.16


@pytest.mark.parametrize(
    ("fps", "vsync_ms", "on_vsync"),
    [
        (90.0, 1000 / 90, True),
        (45.0, 1000 / 90, True),
        (30.0, 1000 / 90, True),
        (22.5, 1000 / 90, True),
        (45.0, 1000 / 89.99, True),  # a headset's measured refresh rate, a little off 90 Hz
        (38.0, 1000 / 90, False),
        (30.2, 1000 / 90, False),  # 0.7 % before the 3rd vsync: held 3 % before it, on the median
        (120.0, 1000 / 90, False),  # faster than the display
        (90.0, 0.0, False),  # no refresh period known
        (90.0, float("nan"), False),
    ],
)
def test_a_target_on_a_vsync_holds_frames_on_time_one_between_holds_the_median(fps, vsync_ms, on_vsync):
    c = BudgetController(target_fps=fps, vsync_ms=vsync_ms)
    assert c.on_vsync is on_vsync
    assert c.share == c.state()["share"] == (0.1 if on_vsync else 0.5)


@pytest.mark.parametrize("seed", [1, 2])
def test_on_a_vsync_target_nine_in_ten_frames_make_their_vsync_where_frames_scatter(seed):
    """Frames scattered as on the two-core machine (15 % jitter, a fifth slowed 1.3-2x): at 30 fps
    on 90 Hz a frame later than 33.3 ms is shown at the 4th vsync. Holding the median there would
    show about half of them late; the tracker holds the 90th percentile instead."""

    def late_share(vsync_ms: float) -> float:
        c = BudgetController(target_fps=30.0, initial_budget=20_000, vsync_ms=vsync_ms)
        r = SimulatedRenderer(base_ms=17.0, ns_per_point=400.0, jitter=0.15, latency=2, contention=0.2, seed=seed)
        h = run_hold(c, r, frames=900, step_at=None)
        return float(np.mean(h.frame_ms[200:] > c.target_ms))

    assert late_share(1000 / 90) < 0.15
    assert late_share(0.0) > 0.3  # no refresh period known: the median is held, 3 % before the target


def test_saturated_replaces_the_drawn_fraction():
    """Coarse nodes: the selection draws 89 % of the budget (its hysteresis band less one node), yet
    the budget is what limits it; ``saturated`` says so, and an unsaturated frame never raises."""
    c = BudgetController(initial_budget=20_000, min_budget=20_000)
    for _ in range(10):
        c.update(4.0, points_drawn=int(0.89 * c.budget))
    assert c.budget == 20_000  # the fraction test blocks
    for _ in range(10):
        c.update(4.0, points_drawn=int(0.89 * c.budget), saturated=True)
    assert c.budget > 25_000
    b = c.budget
    for _ in range(10):
        c.update(4.0, points_drawn=b, saturated=False)  # e.g. still loading
    assert c.budget == b
    assert c.update(100.0, saturated=False) < b  # late frames cut regardless


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"), 0.0, -5.0])
def test_a_non_finite_or_non_positive_frame_time_is_ignored(bad):
    c = BudgetController(initial_budget=1_000_000)
    for _ in range(5):
        c.update(8.0)
    before, frames, avg = c.budget, c.frames, c.state()["frame_ms_avg"]
    assert c.update(bad) == before
    assert c.frames == frames and c.state()["frame_ms_avg"] == avg and c.state()["ignored_frames"] == 1
    # the controller still works afterwards: late frames cut, headroom raises again
    for _ in range(c.confirm_late - 1):
        c.update(30.0)
    pre = c.budget
    assert pre <= before and c.update(30.0) <= 0.5 * pre + 1
    for _ in range(50):
        b = c.update(5.0)
    assert b > c.min_budget and np.isfinite(c.state()["frame_ms_avg"])


def test_the_floor_comes_from_the_scene_and_follows_the_view():
    """A machine where even 20k points are late: the budget goes down to the scene's floor (the
    roots in view), not to a constant, rises to a new floor at once, and says why it is late."""
    c = BudgetController(target_fps=40.0, initial_budget=200_000, cooldown_frames=0)
    r = SimulatedRenderer(base_ms=10.0, ns_per_point=700.0, jitter=0.0, latency=0)  # 0.7 us a point
    for _ in range(200):
        ms, drawn = r.frame(c.budget)
        c.update(ms, drawn, saturated=True, floor=8_000)
    ideal = r.budget_for(c.setpoint_ms)  # ~20.7k points: below the constant 100k the floor used to be
    assert abs(c.budget / ideal - 1.0) < 0.05
    assert c.state()["limit"] == "" and c.state()["floor"] == 8_000
    c.update(ms, drawn, saturated=True, floor=30_000)  # the view turned: more roots in view
    assert 30_000 <= c.budget <= 30_000 * (1 + c.track_step)
    for _ in range(100):
        ms, drawn = r.frame(c.budget)
        c.update(ms, drawn, saturated=True)  # the floor is kept while none is passed
    st = c.state()
    assert c.budget == 30_000 and st["limit"] == "floor" and "out of reach" in st["limit_reason"]
    assert "30000 points" in st["limit_reason"]


def test_a_view_with_little_to_draw_is_reported_not_raised():
    c = BudgetController(initial_budget=500_000)
    for _ in range(100):
        c.update(3.0, points_drawn=40_000, saturated=False, floor=5_000)
    assert c.budget == 500_000 and c.state()["limit"] == "scene"
    c.enabled = False
    assert c.state()["limit"] == ""


@pytest.mark.parametrize("contention", [0.05, 0.1, 0.2])
def test_the_median_frame_time_holds_the_target_on_a_shared_machine(contention):
    """Other processes slow 10-20 % of the frames by 1.3-2x: those frames are not a change of
    cost, and cutting for each one would hold the median far below the target."""
    c = BudgetController(target_fps=10.0, initial_budget=50_000)
    r = SimulatedRenderer(base_ms=17.0, ns_per_point=900.0, jitter=0.05, latency=1, contention=contention, seed=7)
    h = run_hold(c, r, frames=700, step_at=None)
    assert abs(np.median(h.frame_ms[200:]) / c.target_ms - 1.0) < 0.05


def test_a_cut_for_a_burst_of_slowed_frames_is_undone_fast_and_no_further():
    """Another process slows four frames in a row 2x: the least of them is that late, so the
    controller cuts as for a change of cost. When the frames are fast again the budget goes back
    to where the cut began within a few frames (at the tracker's pace it would take dozens), and
    the fast way back stops there."""
    c = BudgetController(target_fps=1000 / 72, initial_budget=100_000)

    def ms(budget: int) -> float:  # llvmpipe at scale 0.5 without EDL: 17 ms + 0.4 us a point
        return 17.0 + 0.0004 * budget

    b = c.budget
    for _ in range(400):
        b = c.update(ms(b))
    held = b
    for _ in range(c.confirm_late):
        b = c.update(2.0 * ms(b))
    assert b < 0.6 * held  # cut
    path = []
    for _ in range(12):
        b = c.update(ms(b))
        path.append(b)
    assert max(path) <= 1.05 * held  # no further than where the cut began
    assert path[-1] >= 0.9 * held  # and back there in a dozen frames


@pytest.mark.parametrize("contention", [0.2, 0.3])
def test_the_median_holds_when_other_processes_slow_runs_of_frames(contention):
    """On the shared machine a burst of other work slows several frames in a row (frames of a
    tenth of a second outlast it less often than frames of 11 ms): the median still holds."""
    c = BudgetController(target_fps=1000 / 72, initial_budget=600_000)
    r = SimulatedRenderer(
        base_ms=17.0, ns_per_point=400.0, jitter=0.1, latency=2, contention=contention, contention_frames=4, seed=3
    )
    h = run_hold(c, r, frames=800, step_at=None)
    assert abs(np.median(h.frame_ms[200:]) / c.target_ms - 1.0) < 0.05


def _held_error(seeds, **kw) -> tuple[float, float]:
    """Mean over seeds of the median frame time's error against the setpoint, and the mean trim:
    a third of the frames slowed 1.3-2x in runs of four, 15 % jitter (the live sweep's plant)."""
    errs, trims = [], []
    for seed in seeds:
        c = BudgetController(target_fps=1000 / 90, initial_budget=200_000, vsync_ms=1000 / 90, **kw)
        r = SimulatedRenderer(
            base_ms=31.0, ns_per_point=210.0, jitter=0.15, latency=2, contention=0.3, contention_frames=4, seed=seed
        )
        h = run_hold(c, r, frames=900, step_at=None)
        errs.append(np.median(h.frame_ms[200:]) / c.setpoint_ms - 1.0)
        trims.append(c.trim)
    return float(np.mean(errs)), float(np.mean(trims))


def test_the_trim_makes_up_for_a_median_held_low_by_runs_of_slowed_frames():
    untrimmed, _ = _held_error(range(4), trim_max=0.0)
    trimmed, trim = _held_error(range(4))
    assert untrimmed < -0.015  # the asymmetric rules alone: the median 2-3 % under the setpoint
    assert -0.01 < trimmed < 0.015 and 0.0 < trim <= 0.1


def test_the_trim_never_aims_within_the_headroom_of_the_vsync():
    """A target on a vsync (11.1 ms of 90 Hz) keeps its margin: frames on time come first there."""
    c = BudgetController(target_fps=90.0, initial_budget=50_000, vsync_ms=1000 / 90)
    r = SimulatedRenderer(base_ms=2.0, ns_per_point=50.0, jitter=0.15, latency=2, contention=0.3, contention_frames=4)
    run_hold(c, r, frames=900, step_at=None)
    assert c.trim == 0.0
    near = BudgetController(target_fps=1000 / 31.0, initial_budget=50_000, vsync_ms=1000 / 90)  # 31 of 33.3 ms
    run_hold(
        near,
        SimulatedRenderer(base_ms=2.0, ns_per_point=50.0, jitter=0.15, latency=2, contention=0.3, contention_frames=4),
        frames=900,
        step_at=None,
    )
    assert 0.0 < near.trim <= (1000 / 30 * 0.97) / 31.0 - 1.0 + 1e-12


def test_the_trim_stays_zero_where_nothing_biases_the_median_or_the_budget_cannot_move_it():
    steady = BudgetController(target_fps=80.0, initial_budget=500_000, vsync_ms=1000 / 90)  # 12.5 of 22.2 ms
    run_hold(steady, SimulatedRenderer(base_ms=2.0, ns_per_point=3.0, jitter=0.01, latency=1, seed=2), frames=900)
    assert steady.trim < 0.005
    everything_drawn = BudgetController(target_fps=80.0, initial_budget=50_000, vsync_ms=1000 / 90)
    for _ in range(300):  # early with the whole view drawn: no budget moves the frame time
        everything_drawn.update(0.93 * everything_drawn.setpoint_ms, saturated=False)
    assert everything_drawn.trim == 0.0 and everything_drawn.limit()[0] == "scene"
