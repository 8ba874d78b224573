import numpy as np
import pytest

from services.lod.synthetic import terrain_nodes


@pytest.fixture(scope="session")
def terrain():
    """2047 nodes over 4 km x 4 km, ~10k points a node."""
    return terrain_nodes(2047, seed=3)


@pytest.fixture(scope="session")
def rng():
    return np.random.default_rng(12345)
