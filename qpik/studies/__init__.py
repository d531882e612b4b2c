"""Studies: many runs, one report. Built on :mod:`qpik.runs`, spread by :mod:`qpik.studies.parallel`.

- :mod:`~qpik.studies.compare`: several controllers on one scene;
- :mod:`~qpik.studies.grid` and :mod:`~qpik.studies.sweep`: one controller over a parameter grid;
- :mod:`~qpik.studies.campaign`: every controller on many random scenes;
- :mod:`~qpik.studies.parallel`: the executor (local processes or Dask), interruptible by Ctrl-C.
"""
