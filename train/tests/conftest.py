import os

import pytest
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# one thread: on a shared 2-core machine OpenMP spinning makes torch 50x slower
torch.set_num_threads(1)


@pytest.fixture
def repo_root():
    return ROOT
