import numpy as np
import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "piezoavc",
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    derandomize=True,
)
settings.load_profile("piezoavc")


@pytest.fixture
def rng():
    """A seeded generator per test (never a global seed)."""
    return np.random.default_rng(20261213)
