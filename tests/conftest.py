"""Fixtures shared by test modules: the tiny local sweep (run once per session), one torch
thread."""

from __future__ import annotations

import pytest

from tests.sweep_support import tiny


@pytest.fixture(scope="session")
def data_dir(tmp_path_factory):
    """The tiny sweep's data folder (demonstrations, in-hand data, estimators)."""
    return tmp_path_factory.mktemp("demos")


@pytest.fixture(scope="session")
def local_run(tmp_path_factory, data_dir):
    """``(out, results.csv)`` of the tiny peg sweep on two local workers."""
    from benchmarks import sweep

    out = tmp_path_factory.mktemp("sweep-local")
    results = sweep.run_sweep(tiny(), out, data_dir=data_dir, workers=2, progress=False)
    return out, results


@pytest.fixture(scope="module")
def one_torch_thread():
    """torch on one thread for the module (``pytest.mark.usefixtures("one_torch_thread")``)."""
    import torch

    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(prev)
