"""The collector kept out of a frame loop: start-up objects frozen, every pause measured."""

import gc

from services.runtime.gc_pauses import GcPauses


def test_freeze_moves_what_exists_out_of_the_collectors_reach_and_the_loops_pauses_are_counted():
    held = [[i] for i in range(50_000)]  # a service's long-lived state: tracked containers
    pauses = GcPauses()
    gc.disable()  # only the collections this test asks for: the counts below are exact
    try:
        gc.collect()
        assert pauses.collections == 1 and pauses.full_collections == 1
        frozen = pauses.freeze()
        assert frozen >= len(held)
        assert pauses.counters()["gc_collections"] == 0  # counted from the freeze on
        tracked = {id(o) for o in gc.get_objects()}
        assert not any(id(d) in tracked for d in held[:100])  # a full collection no longer walks them
        garbage = []
        garbage.append(garbage)  # a cycle made in the loop is still collected
        del garbage
        assert gc.collect() >= 1
        c = pauses.counters()
        assert c["gc_collections"] == 1 and c["gc_full_collections"] == 1
        assert 0.0 <= pauses.longest_ms <= pauses.total_ms
        assert c["gc_frozen_objects"] == frozen
    finally:
        gc.enable()
        pauses.close()
        gc.unfreeze()
    assert pauses._on_collect not in gc.callbacks
