"""Monte Carlo robustness at scale: ``risefly montecarlo`` (uncertainty as data, batched engine, resumable sweeps).

Modules: :mod:`.uncertainty` (the ``[uncertainty]``/``[requirement]`` tables), :mod:`.batched`
(the compiled many-run kernel), :mod:`.sweep` (draws -> plants -> metrics, one chunk),
:mod:`.runner` (local threads or a Dask cluster), :mod:`.store` (Parquet chunks, resume),
:mod:`.stats` (intervals, CVaR, sensitivity), :mod:`.rare` (subset simulation),
:mod:`.report` (HTML page, worst runs as scenarios), :mod:`.truth` (the ``[true_plant]`` key).
Nothing is imported here, so ``risefly.scenario`` can use :mod:`.truth` cheaply.
"""
