"""The shared-memory pool: create, attach from elsewhere, slot views, unlink by prefix."""

import numpy as np
import pytest

from protocol import shm


@pytest.fixture
def prefix():
    p = f"pcvr_test{np.random.randint(1 << 30)}_"
    yield p
    shm.unlink_prefix(p)


def test_create_attach_write_read(prefix):
    spec = shm.PoolSpec.for_budget(prefix + "pool", 4 << 20, 20000)
    assert spec.slot_bytes % 4096 == 0 and spec.slot_bytes >= 20000 * 16
    owner = shm.Pool.create(spec)
    other = shm.Pool.attach(spec)
    np.frombuffer(owner.slot(2), np.uint8)[:4] = [1, 2, 3, 4]
    assert bytes(other.slot(2)[:4]) == b"\x01\x02\x03\x04"
    assert shm.segments(prefix) == [prefix + "pool"]
    other.close()
    owner.close()
    with pytest.raises(shm.ShmError, match="already exists"):
        shm.Pool.create(spec)
    assert shm.unlink_prefix(prefix) == [prefix + "pool"]
    assert shm.segments(prefix) == []
    with pytest.raises(shm.ShmError, match="does not exist"):
        shm.Pool.attach(spec)


def test_short_prefix_refused():
    with pytest.raises(ValueError):
        shm.unlink_prefix("pcvr")


def test_generation_header_is_shared(prefix):
    spec = shm.PoolSpec(prefix + "pool", 3, 4096)
    assert spec.header_bytes == 4096 and spec.nbytes == 4096 + 3 * 4096
    owner = shm.Pool.create(spec)
    other = shm.Pool.attach(spec)
    owner.gen[1] += np.uint64(1)
    np.frombuffer(owner.slot(0), np.uint8)[:1] = 7
    assert int(other.gen[1]) == 1 and int(other.gen[0]) == 0
    assert bytes(other.slot(0)[:1]) == b"\x07"  # slots start after the header
    other.close()
    owner.close()


def test_a_pool_larger_than_dev_shm_is_refused_at_once(prefix):
    """ftruncate alone would accept it (tmpfs reserves nothing) and the loader die of SIGBUS later."""
    import os

    st = os.statvfs("/dev/shm")
    free = st.f_bavail * st.f_frsize
    sb = 1 << 20
    spec = shm.PoolSpec(prefix + "huge", free // sb + 64, sb)
    with pytest.raises(shm.ShmError) as err:
        shm.Pool.create(spec)
    msg = str(err.value)
    assert msg.startswith("cannot create") and msg.endswith(".") and "free" in msg and "\n" not in msg, msg
    assert spec.name not in shm.segments(prefix)
