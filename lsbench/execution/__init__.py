"""Running a suite: planning, fitting, cells, executors and worker isolation.

- :mod:`lsbench.execution.plan`: expands a suite into (approximator × task × seed)
  cells, every name resolved in one registry;
- :mod:`lsbench.execution.fitting`: one fit per approximator and seed, checkpoints;
- :mod:`lsbench.execution.cells`: running one cell into its records;
- :mod:`lsbench.execution.runner`: executors, leases, and the run that stores each cell;
- :mod:`lsbench.execution.isolation`: worker processes with time limits and crash safety;
- :mod:`lsbench.execution.dask`: the same cells on a Dask distributed cluster;
- :mod:`lsbench.execution.reproduce`: a published board's cells run again.
"""
