"""Storage of results: records, their provenance, the SQLite store, and results files.

(Named ``storage`` so that ``lsbench.results``, the pandas API, stays a function.)

- :mod:`lsbench.storage.records`: versioned pydantic records of one metric or failure;
- :mod:`lsbench.storage.provenance`: hardware, software and hashes behind each record;
- :mod:`lsbench.storage.store`: the append-only SQLite store;
- :mod:`lsbench.storage.exchange`: validated import of ``results.json`` files;
- :mod:`lsbench.storage.export`: a suite's records as one file (``lsbench export``).
"""
