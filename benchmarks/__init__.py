"""Long measurements, run from the repository root and never imported by the runtime
(``tests/test_layering.py`` checks it): ``python -m benchmarks.sim`` (simulator and slave
tick, ``make bench``), ``python -m benchmarks.page`` (the operator page's cost; ``--real``
with the real master and slave, :mod:`benchmarks.page_real`)."""
