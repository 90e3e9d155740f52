"""Robust tuning of a scenario's values (gains) with Optuna: ``shoal tune FILE``.

* :mod:`shoal.tune.spec`: tune files (schema, validation, :func:`~shoal.tune.spec.load_tune`);
* :mod:`shoal.tune.objective`: one trial's draws as one engine batch, and its score;
* :mod:`shoal.tune.study`: the Optuna study in the results folder (resume, Dask);
* :mod:`shoal.tune.outputs`: best trials on held-out draws, history, importances, the
  Pareto front and the tuned scenario file.

From Python::

    from shoal.tune.spec import load_tune
    from shoal.tune.study import run_tune, open_study, trials_frame

    tune = load_tune("tunes/paper-robust.toml")
    run_tune(tune, "shoal-results/tunes/paper-robust")
    df = trials_frame(open_study(tune, "shoal-results/tunes/paper-robust"), tune)
"""
