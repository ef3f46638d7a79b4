"""armstack.experiments: what the scripted tasks share, between the Drake
systems and the scripts.

    cli        numeric command-line options, checked while argparse parses them
    report     task outputs: argument plumbing, atomic JSON, plots, index.html
    catalogue  the controllers every task compares, with their standard
               weights and rates, and the alternating torque pulse
    tasks      loading an arm, building and running one closed loop, metrics
    sweeps     one built loop run many times with fresh Contexts (and why:
               pydrake 1.51 never frees a diagram that holds a Python system)
    campaign   Monte-Carlo robustness runs, on Dask or serially

Imports go one way: ``experiments`` uses ``systems``, ``stack`` and
``models``; none of them imports ``experiments``.  Importing this package,
``cli`` or ``report`` loads no pydrake (``scripts/bench_models.py`` and
``scripts/solve.py`` use them without Drake); the other modules load it.
"""
