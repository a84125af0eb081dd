"""Evaluation: one episode runner, its record, statistics, sweeps and their reports.

* :mod:`.episode`: :func:`~.episode.run_episode` (the one evaluation loop), :func:`~.episode.run_one`
  and :class:`~.episode.EpisodeRecord`;
* :mod:`.stats`: mean, std and 95 % intervals over episodes;
* :mod:`.sweep`: blocks of episodes, locally or as Ray tasks, with partial outputs on Ctrl-C;
* :mod:`.evaluate`, :mod:`.benchmark`, :mod:`.gap_report`, :mod:`.demos`: the commands' work;
* :mod:`.reports`: tables, number formats, the benchmark's files and plots.
"""
