import os
import sys

import pytest

TRAIN = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROOT = os.path.dirname(TRAIN)
sys.path.insert(0, TRAIN)

import torch  # noqa: E402

# one thread: on a shared 2-core machine OpenMP spinning makes torch 50x slower
torch.set_num_threads(1)


@pytest.fixture
def repo_root():
    return ROOT
