import pytest
import torch as th


@pytest.fixture(autouse=True)
def _single_thread():
    """Tests share 2 cores with each other and with CI: one torch thread each."""
    th.set_num_threads(1)
    yield
