"""The benchmark: a grid of episodes, tidy records, metrics, comparison tables, report, figures.

``hri-games bench`` (:mod:`hri_games.benchmarks.cli`) is the front door; in Python::

    from hri_games.benchmarks.spec import load_suite
    from hri_games.benchmarks.runner import run_suite
    from hri_games.benchmarks.outputs import write_outputs

    suite = load_suite("paper").filter(backends=["point"])
    result = run_suite(suite, "results/paper", workers=2, resume=True)
    markdown, files = write_outputs("results/paper", result.records, command="...", report="paper")

Modules:

- :mod:`.spec` (and :mod:`.spec_blocks`): suites as TOML data (``suites/*.toml``) -> cells.
- :mod:`.episode`: one cell = one episode (agents, env, loop, record).
- :mod:`.runner` and :mod:`.executors`: the grid through a serial or process-pool executor,
  resumable; :mod:`.store`: atomic files and provenance.
- :mod:`.series`, :mod:`.metrics`, :mod:`.agent_metrics`: time series and per-episode metrics.
- :mod:`.outcomes`: how an episode ended (ok, diverged, error, safety stop), for every output.
- :mod:`.tables`, :mod:`.report`, :mod:`.plots`, :mod:`.outputs`: aggregation and presentation.
- :mod:`.perf`: the performance suite (speed and memory against same-run references).
"""
