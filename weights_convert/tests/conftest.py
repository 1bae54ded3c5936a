"""pytest setup: import path for ``mib_ref`` and the scripts, two CPU threads, shared fixtures."""

import os
import sys

import pytest
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
torch.set_num_threads(2)

from mib_ref.synth import synthetic_export  # noqa: E402


@pytest.fixture(scope="session")
def exports(tmp_path_factory):
    """Tiny synthetic train/val ``mib export`` files."""
    d = tmp_path_factory.mktemp("exports")
    tr, va = str(d / "train.safetensors"), str(d / "val.safetensors")
    synthetic_export(tr, windows=48, seed=1)
    synthetic_export(va, windows=16, seed=2)
    return tr, va
