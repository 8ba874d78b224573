"""Traversal mechanics: the heap, and stability from frame to frame (hysteresis)."""

import numpy as np

from services.lod.kernel import _pop, _push
from services.lod.selection import select
from services.lod.synthetic import stereo_eyes, terrain_nodes
from services.lod.types import CloudView, SelectionRequest


def test_heap_pops_highest_priority_first_ties_by_lower_index(rng):
    n = 500
    p = rng.integers(0, 50, n).astype(float)
    p[:5] = np.inf
    idx = rng.permutation(n).astype(np.int64)
    hp, hi = np.empty(n), np.empty(n, np.int64)
    size = 0
    for a, b in zip(p, idx):
        size = _push(hp, hi, size, a, b)
    out = []
    while size:
        out.append((hp[0], hi[0]))
        size = _pop(hp, hi, size)
    assert out == sorted(zip(p.tolist(), idx.tolist()), key=lambda t: (-t[0], t[1]))


def _converge(cv, eyes, budget, frames=60, hysteresis=0.05):
    """Frames at a fixed pose with an instant loader: every request is resident next frame."""
    resident = frozenset()
    prev = None
    history = []
    for _ in range(frames):
        prev = select(SelectionRequest((cv,), eyes, budget, resident=resident, previous=prev, hysteresis=hysteresis))
        history.append(prev)
        if prev.load:
            resident = resident | frozenset(prev.load)
    return prev, resident, history


def test_fixed_pose_converges_then_never_changes():
    nodes = terrain_nodes(4095, seed=7)
    cv = CloudView("t", nodes)
    eyes = stereo_eyes((1800.0, 2100.0, 25.0), 40.0, -8.0)
    last, resident, hist = _converge(cv, eyes, 2_000_000)
    settled = [i for i, s in enumerate(hist) if not s.load][0]
    assert settled < 30 and last.points_drawn > 0.9 * 2_000_000
    tail = [s.draw_node.tolist() for s in hist[settled:]]
    assert all(t == tail[0] for t in tail)
    # while loading, coarse far nodes may give way to finer near ones, but the budget stays spent
    full = [s.points_selected > 0.9 * 2_000_000 for s in hist]
    first = full.index(True)
    assert first < settled and all(full[first:])


def _wobble(hysteresis):
    nodes = terrain_nodes(4095, seed=7)
    cv = CloudView("t", nodes)
    eyes = stereo_eyes((1800.0, 2100.0, 25.0), 40.0, -8.0)
    base = 2_000_000
    prev, resident, _ = _converge(cv, eyes, base, hysteresis=hysteresis)
    resident = frozenset(("t", n) for n in range(len(nodes)))
    sets = []
    for k in range(60):
        budget = int(base * (1.0 + 0.02 * np.sin(k * 1.3)))  # a controller's wobble, +-2 %
        prev = select(SelectionRequest((cv,), eyes, budget, resident=resident, previous=prev, hysteresis=hysteresis))
        assert prev.points_selected <= budget
        sets.append(prev.drawn_keys)
    return len(set(sets[10:]))  # after a transient: the first troughs may trim a full budget


def test_budget_wobble_inside_the_hysteresis_band_does_not_pop_nodes():
    # New nodes enter below budget x (1 - h), old ones leave above the budget: a band of h = 5 %
    # absorbs a peak-to-peak wobble of 4 %.
    assert _wobble(0.05) == 1
    assert _wobble(0.0) > 1  # without hysteresis the same wobble does pop nodes


def test_head_jitter_does_not_swap_two_nodes_tied_at_the_budget_edge():
    # Two equal nodes left and right of the view; the budget fits one. Head tremor swaps their
    # priorities every few frames; the priority bonus of last frame's node keeps the incumbent.
    from tests.services.lod.reference import hand_tree

    clouds = tuple(
        CloudView(cid, hand_tree([((50.0, y - 2, -2.0), (54.0, y + 2, 2.0))], [-1], [1000], [0.1]))
        for cid, y in (("left", 8.0), ("right", -8.0))
    )
    winners = {}
    for h in (0.05, 0.0):
        prev = None
        jrng = np.random.default_rng(4)
        seq = []
        for k in range(40):
            pos = jrng.normal(0, 0.01, 3)  # 1 cm tremor
            eyes = stereo_eyes(pos, jrng.normal(0, 0.2), jrng.normal(0, 0.2))
            prev = select(
                SelectionRequest(clouds, eyes, 1500, resident={"left": [0], "right": [0]}, previous=prev, hysteresis=h)
            )
            assert len(prev.draw) == 1
            seq.append(prev.draw[0].cloud_id)
        winners[h] = len(set(seq))
    assert winners[0.05] == 1
    assert winners[0.0] == 2  # the same tremor without hysteresis flips between them


def test_hysteresis_carries_over_when_a_cloud_is_added():
    a = terrain_nodes(2047, seed=1)
    b = terrain_nodes(255, size=(50.0, 50.0), seed=2)
    eyes = stereo_eyes((1000.0, 1000.0, 20.0), 10.0, -5.0)
    res = {"a": np.arange(len(a)), "b": np.arange(len(b))}
    far_b = np.eye(4)
    far_b[:3, 3] = (-9000.0, 0.0, 0.0)  # behind: takes nothing
    one = select(SelectionRequest((CloudView("a", a),), eyes, 1_000_000, resident=res))
    two = select(
        SelectionRequest(
            (CloudView("b", b, far_b), CloudView("a", a)), eyes, int(1_000_000 * 0.97), resident=res, previous=one
        )
    )
    # 3 % less budget: with last frame's nodes carried over only the tail may go, nothing new comes
    kept = {n for c, n in two.drawn_keys if c == "a"}
    assert kept <= {n for _, n in one.drawn_keys}
    assert len(kept) >= len(one.draw) - 3
