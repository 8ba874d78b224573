"""A late ``slot_release`` (one whose generation is no longer the slot's) does not unpin a slot the
loader has since written again: the new node stays pinned until render releases *it*."""

import os
import time

import pytest

from protocol import codec, shm
from protocol import messages as M
from services.runtime.transport import recv, send

from .test_service_process import loader_process, request, wait_for

SLOTS = 4


@pytest.fixture
def loader(tmp_path):
    def spec_for(ds, name):
        assert len(ds.nodes) >= 2 * SLOTS + 1
        return shm.PoolSpec(name, SLOTS, shm.slot_bytes_for(int(ds.nodes.own_count.max())))

    with loader_process(tmp_path, f"pcvr_lrel{os.getpid()}_", spec_for) as ld:
        yield ld


def _ready(sock, secs):
    got, end = [], time.monotonic() + secs
    while time.monotonic() < end:
        if sock.poll(50):
            env = recv(sock)
            if env is not None and env.type == "node_ready":
                got.append(codec.decode(env))
    return got


def _release(loader, epoch, pairs):
    send(loader["out"], M.SlotRelease(epoch, [[int(s), int(g)] for s, g in pairs]), sender="render")


def test_a_stale_generation_release_leaves_the_reused_slot_pinned(loader):
    wait_for(loader["in"], "loader_hello")
    request(loader["out"], list(range(SLOTS)), seq=1)
    first = [wait_for(loader["in"], "node_ready") for _ in range(SLOTS)]
    epoch = first[0].epoch
    _release(loader, epoch, [(m.slot, m.gen) for m in first])  # all cached, first[0]'s slot oldest
    time.sleep(0.3)
    request(loader["out"], [SLOTS], seq=2)  # reuses the oldest cached slot
    reused = wait_for(loader["in"], "node_ready")
    old = next(m for m in first if m.slot == reused.slot)
    assert reused.gen == old.gen + 1 == int(loader["pool"].gen[reused.slot])
    _release(loader, epoch, [(old.slot, old.gen)])  # late: the slot's generation moved on
    time.sleep(0.3)
    # four more nodes: three cached slots are free to reuse, the reused one is pinned (render has not copied it)
    request(loader["out"], list(range(SLOTS + 1, 2 * SLOTS + 1)), seq=3)
    got = _ready(loader["in"], 1.5)
    assert len(got) == SLOTS - 1 and reused.slot not in [m.slot for m in got], [(m.node, m.slot) for m in got]
    # render's own release of the new node (its generation) frees it: the last node loads there
    _release(loader, epoch, [(reused.slot, reused.gen)])
    last = wait_for(loader["in"], "node_ready")
    assert last.slot == reused.slot and last.node == 2 * SLOTS
