"""Benchmarks: how fast planning and perception are on this machine (``handloop bench``).

Speed is measured here and only here, as medians and spreads against stated targets, never in
timed test asserts. A benchmark may use every layer (executive, skills, sim), so this package sits
beside the CLI above them, and nothing but the CLI imports it.

- :mod:`handloop.bench.motion`: whole-task planning latency, stage by stage.
- :mod:`handloop.bench.perception`: time per camera frame and pose errors against ground truth.
"""
