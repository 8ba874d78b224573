import pytest

from protocol.dataset import open_dataset
from tests.services.interaction import utm as U


@pytest.fixture(scope="session")
def utm(tmp_path_factory):
    """The UTM-scale dataset (:mod:`tests.services.interaction.utm`), built once, open."""
    pytest.importorskip("laspy")
    path, ints = U.build(tmp_path_factory.mktemp("utm"))
    ds = open_dataset(path)
    assert ds.meta.node_count > 7  # a real tree: pruning has something to prune
    yield {"ds": ds, "ints": ints, "path": path}
    ds.close()
