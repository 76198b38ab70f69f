"""The low-adhesion detection pipeline: the only package here with file I/O.

The stage spine (``pipeline/stages/``, one thin module per ``adhesion`` subcommand,
each a ``run_cli(args)`` over library calls; a stage never imports another stage)::

    simulate -> ingest -> features -> train -> evaluate -> promote -> score
                   ^                     ^                           |
              vehicle logs            retrain (scheduled: ingest, features, train, evaluate, promote)
    figures: the paper's figures from simulated runs

The layers, each importing only those below it (checked by import-linter, ``.importlinter``)::

    pipeline.cli                      the command line
    pipeline.stages                   one module per stage
    pipeline.report                   HTML report, plots, the paper's figures
    pipeline library                  config, storage, dataset, ingestion, adapters, references,
                                      feature_config, feature_table, training, evaluation, model_io,
                                      scoring, partitions, sections, engines, tracking, locks, ...
    features | models                 pure numerics: S&G, alignment, KBF, windows | classifiers, metrics
    railsim                           the plan-view Mk.3 simulator (physics library)

docs/architecture.md says where a new logger format, a new model and a new feature go.
"""
