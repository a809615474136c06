"""Seeded generators of realistic synthetic bench data from known parameters.

Used by the tests (recover known truth) and by ``datasets/generate_bench.py``, which writes the
shipped ``datasets/bench/`` files. Every generator takes a ``seed``; the same seed gives the same
data bit for bit.
"""
