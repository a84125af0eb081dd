"""Policies, evaluation, training and the ``voroflock`` command, built on voroflock_env's API.

Layers, each importing only those below it (function-local imports included;
``tests/test_layering.py`` keeps it so)::

    cli.py          the `voroflock` command: parses, dispatches, prints
    training/       SB3 and RLlib trainers, training modes, configs, run start/end
    evaluation/     one episode runner + one record type, stats, sweeps, reports
    policies/       the Policy interface, scripted, Olfati-Saber, learned loaders, registry
    distributed.py  seeds.py      leaves: Ray tasks; the env-seed ranges
    ---------------------------------------------------------------------------
    voroflock_env   the library: never imports baselines
"""
