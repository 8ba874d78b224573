"""The loader service's pieces: node -> slot bytes (exact positions), the slot table's LRU."""

import numpy as np
import pytest

from protocol.dataset import COORDINATE_COLUMNS, open_dataset
from protocol.point_layout import SCHEME_COLUMNS, SlotLayout
from services.loader.service import write_node
from services.loader.shm_pool import CACHED, FREE, PINNED, SlotTable

DATA = __import__("pathlib").Path(__file__).resolve().parents[3] / "data"


@pytest.fixture(scope="module")
def autzen(tmp_path_factory):
    from services.loader.build import build_dataset

    out = tmp_path_factory.mktemp("ds") / "autzen.pcvr"
    build_dataset([str(DATA / "autzen_trim.laz")], str(out), leaf_size=5000)
    with open_dataset(out) as ds:
        yield ds


@pytest.mark.parametrize(
    "scheme,layout",
    [
        ("rgb", "rgba8"),
        ("classification", "u8"),
        ("intensity", "u16"),
        ("return_number", "u8x2"),
        ("elevation", "none"),
    ],
)
def test_write_node_positions_relative_to_node_centre(autzen, scheme, layout):
    node = int(np.argmax(autzen.nodes.own_count))
    buf = bytearray(20000 * 16 + 64)
    count, got_layout, origin, _ = write_node(autzen, node, scheme, memoryview(buf))
    assert got_layout == layout and count == autzen.nodes.own_count[node]
    pos, attr = SlotLayout(layout, count).views(buf)
    world = autzen.node_xyz_world(node)
    assert np.allclose(origin, (autzen.nodes.bbox_min[node] + autzen.nodes.bbox_max[node]) / 2)
    err = np.abs(pos.astype(np.float64) + np.asarray(origin) - world).max()
    assert err < 1e-3  # feet at ~1e6: float32 relative keeps sub-mm
    if layout == "rgba8":
        assert attr[:, 3].min() == 255 and attr[:, :3].max() > 0
    if layout == "u8":
        assert set(np.unique(attr)) <= {1, 2}


def test_write_node_refuses_a_too_small_slot(autzen):
    with pytest.raises(ValueError, match="needs"):
        write_node(autzen, 0, "rgb", memoryview(bytearray(64)))


def test_slot_table_lru_never_evicts_pinned():
    t = SlotTable(3)
    slots = [t.acquire() for _ in range(3)]
    for i, s in enumerate(slots):
        t.pin(s, (0, i, "rgba8"))
    assert t.acquire() is None  # all pinned: loading waits
    t.release(slots[1], now=1.0)
    t.release(slots[0], now=2.0)
    assert t.state[slots[1]] == CACHED and t.lookup((0, 1, "rgba8")) == slots[1]
    s = t.acquire()  # least recently released goes first
    assert s == slots[1] and t.lookup((0, 1, "rgba8")) is None and t.evictions == 1
    t.pin(s, (1, 9, "u8"))
    assert t.counts() == {"free": 0, "pinned": 2, "cached": 1, "evictions": 1}
    assert t.release_all() == 2 and t.state[slots[2]] == CACHED
    t.give_back(t.acquire())
    assert FREE in t.state and PINNED not in t.state


def test_scheme_layout_is_one_rule():
    from services.loader.service import scheme_layout

    have = ("red", "green", "blue", "classification", "intensity", "return_number", "number_of_returns")
    assert scheme_layout("rgb", have) == (("red", "green", "blue"), "rgba8")
    assert scheme_layout("rgb", ("intensity",)) == ((), "none")  # missing columns: positions only
    assert scheme_layout("elevation", have)[1] == "none" and scheme_layout("level", ())[1] == "none"
    with pytest.raises(KeyError):
        scheme_layout("bogus", have)


def _stub_loader():
    import logging
    from collections import deque

    from services.loader.service import Loader

    ld = object.__new__(Loader)
    ld.queue, ld.first_seen, ld.log = deque(), {}, logging.getLogger("test-loader")
    ld.queue_scheme, ld.request_ts = "rgb", 0.0
    ld.stats = {"dropped": 0, "requests": 0, "bad_requested": 0}
    ld.bad, ld.told = {}, {}
    return ld


def _request(ld, nodes, ts=1.0, scheme="rgb"):
    from protocol import messages as M
    from protocol.envelope import make

    n = np.asarray(nodes, np.int32)
    msg = M.LoadRequest(1, np.zeros(len(n), np.int32).tobytes(), n.tobytes(), scheme)
    ld.on_load_request(make(msg.TYPE, {}, sender="lod"), msg)


def test_dropped_counts_only_queued_nodes_the_new_request_no_longer_wants():
    ld = _stub_loader()
    _request(ld, [1, 2, 3, 4])
    assert ld.stats["dropped"] == 0
    for _ in range(3):  # lod repeats the same list every half second
        _request(ld, [1, 2, 3, 4])
    assert ld.stats["dropped"] == 0 and ld.stats["requests"] == 4
    ld.queue.popleft()  # node 1 loaded: not queued any more, so not dropped
    _request(ld, [3, 5])  # 2 and 4 were queued and are no longer wanted
    assert ld.stats["dropped"] == 2 and list(ld.queue) == [(0, 3), (0, 5)]
    _request(ld, [3, 5], scheme="bogus")  # refused: the queue stays
    assert list(ld.queue) == [(0, 3), (0, 5)] and ld.stats["requests"] == 5


def test_a_request_naming_a_bad_node_tells_lod_once_a_second():
    """lod learns a bad node (nodes_unreadable) from the first request that still names it, and
    again only after TELL_AGAIN_S (a restarted lod, a relay lost while render restarted)."""
    from services.loader import service

    ld, told = _stub_loader(), []
    ld.out, ld.send = None, lambda sock, msg: told.append(msg)
    ld.bad = {(0, 2): "points/b0000.arrow is truncated", (0, 7): "points/b0000.arrow is truncated"}
    _request(ld, [1, 2, 3])
    _request(ld, [2, 3, 7])
    _request(ld, [3])
    assert [(m.clouds.tolist(), m.nodes.tolist()) for m in told] == [([0], [2]), ([0], [7])]
    assert ld.stats["bad_requested"] == 2 and ld.stats["requests"] == 3
    ld.told = {k: t - service.TELL_AGAIN_S for k, t in ld.told.items()}  # a second later
    _request(ld, [7, 2])
    assert told[-1].nodes.tolist() == [7, 2] and ld.stats["bad_requested"] == 3


@pytest.mark.parametrize("scheme", sorted(SCHEME_COLUMNS))
def test_a_scheme_reads_exactly_its_columns(autzen, scheme):
    """RGB reads no intensity, classification or GPS time: the loader's read of a node touches the
    coordinates and the scheme's columns only, and no more bytes than those columns hold."""
    seen = []
    real = autzen.read_node

    def recording(node, columns=None):
        seen.append(real(node, columns))
        return seen[-1]

    autzen.read_node = recording
    try:
        node = int(np.argmax(autzen.nodes.own_count))
        count, _, _, _ = write_node(autzen, node, scheme, memoryview(bytearray(20000 * 16 + 64)))
    finally:
        del autzen.read_node
    (batch,) = seen
    assert tuple(batch.schema.names) == COORDINATE_COLUMNS + SCHEME_COLUMNS[scheme]
    sizes = [count * np.dtype(batch.schema.field(c).type.to_pandas_dtype()).itemsize for c in batch.schema.names]
    touched = sum(b.size for col in batch.columns for b in col.buffers() if b is not None)
    # a node's buffers may carry their padding to the next 8 bytes (the build writes slices of a
    # bucket's columns), never more
    assert sum(sizes) <= touched <= sum(-(-n // 8) * 8 for n in sizes)
    assert {"intensity", "classification", "gps_time"} <= set(autzen.schema.names)  # there, and left unread
