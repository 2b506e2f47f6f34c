import os
import sys

import numpy as np
import pytest

# the reference implementations next to the tests
sys.path.insert(0, os.path.dirname(__file__))


@pytest.fixture
def rng():
    return np.random.default_rng(20140501)
