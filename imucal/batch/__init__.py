"""`imucal batch`: one analysis command over many recordings on Dask (docs/batch.md).

:mod:`~imucal.batch.runner` expands the inputs and runs one task per file (a local cluster of
worker processes, or an existing scheduler); :mod:`~imucal.batch.tasks` is the task (the
single-file command in its ``--json`` mode); :mod:`~imucal.batch.identity` names the board a
file came from; :mod:`~imucal.batch.summary` the key numbers per board and the outliers.
"""
