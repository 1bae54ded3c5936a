"""Reference PyTorch implementation of mib's networks, schedule, samplers, data and bundle format.

This package is the Python half of ``docs/FORMATS.md``: the Rust crates in this workspace are tested
against tensors it writes (``golden.py``), and the shipped model bundle is produced by ``train.py``
and ``convert.py`` through it.
"""
