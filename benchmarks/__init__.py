"""Side-by-side benchmarks: ``python -m benchmarks [topic ...] [--quick]``.

Each ``benchmarks/bench_<topic>.py`` exposes ``run(quick: bool) -> list[dict]``; every row has ``name``, ``value``,
``unit`` and, where two things were timed in the same run, ``ratio`` (the machine is shared and noisy, so ratios
measured side by side are the figures to quote, not absolute times).
"""
