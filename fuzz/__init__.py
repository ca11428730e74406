"""A structure-aware fuzz harness for the ``usdinbetween`` command line.

``python -m fuzz --minutes 60`` (from the repository root) mutates small seed files of every
format family (BVH; glTF JSON and GLB; USDA, USDC and USDZ) with byte, token and
structural mutations, runs each case in process against ``usdinbetween.runtime.cli.main``
in a worker process (an address-space cap, a per-case time limit, peak memory measured per
case) and classifies every outcome; see :mod:`fuzz.runner` for the classes and
``python -m fuzz --help`` for the options. The test suite runs a short seeded campaign
(tests/test_hardening_fuzz.py).
"""
