"""Results: records, their provenance, the SQLite store, and results files.

- :mod:`lsbench.results.records`: versioned pydantic records of one metric or failure;
- :mod:`lsbench.results.provenance`: hardware, software and hashes behind each record;
- :mod:`lsbench.results.store`: the append-only SQLite store;
- :mod:`lsbench.results.exchange`: validated import of ``results.json`` files.
"""
