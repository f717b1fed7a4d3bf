"""Test configuration: float64 available everywhere, strict dtype promotion (as in optimistix).

With x64 enabled, float32 inputs still compute in float32, so each test picks its precision by
the dtype of what it passes in.
"""

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)
