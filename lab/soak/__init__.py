"""The soak: an hour of flight with everything on, sampled every minute (``make soak``).

:mod:`lab.soak.run` flies it (``python -m lab.soak``), :mod:`lab.soak.probe` reads the
live processes from ``/proc``, :mod:`lab.soak.judge` turns the samples into verdicts and
:mod:`lab.soak.plot` draws them. The result: ``docs/soak.md``.
"""
