import numpy as np

from services.lod.budget import BudgetController
from services.lod.simulated import SimulatedRenderer, run_hold, settle_index


def test_renderer_frame_time_is_the_known_function_with_latency():
    r = SimulatedRenderer(base_ms=2.0, ns_per_point=4.0, jitter=0.0, latency=1)
    assert r.frame(1_000_000) == (2.0, 0)  # the first frame drew the empty pipeline
    ms, drawn = r.frame(0)
    assert drawn == 1_000_000 and np.isclose(ms, 6.0)
    assert np.isclose(r.budget_for(6.0), 1_000_000)
    capped = SimulatedRenderer(jitter=0.0, latency=0, scene_points=10)
    assert capped.frame(1000)[1] == 10


def test_settle_index():
    t = 10.0
    ms = np.r_[np.full(30, 20.0), np.full(50, 10.1)]
    assert settle_index(ms, t, window=5) == 28  # the median turns once 3 of 5 are good
    assert settle_index(np.full(40, 20.0), t) == 40
    assert settle_index(np.full(40, 10.0), t) == 0


def test_a_frozen_budget_does_not_hold_the_target():
    c = BudgetController(initial_budget=200_000, enabled=False)
    h = run_hold(c, SimulatedRenderer(jitter=0.01), frames=300, step_at=None)
    assert h.within_5pct < 0.05 and h.settle_frames == 300
