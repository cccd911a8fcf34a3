"""Results: records, their provenance, the SQLite store, and results files.

- :mod:`lsbench.results.records`: versioned pydantic records of one metric or failure;
- :mod:`lsbench.results.provenance`: hardware, software and hashes behind each record;
- :mod:`lsbench.results.store`: the append-only SQLite store;
- :mod:`lsbench.results.exchange`: validated import of ``results.json`` files;
- :mod:`lsbench.results.export`: a suite's records as one file (``lsbench export``).
"""

import sys
import types
from typing import Any


class _ResultsPackage(types.ModuleType):
    """This package, callable as :func:`lsbench.api.results`.

    ``lsbench.results(...)`` is the documented API, and ``lsbench.results`` is also this
    subpackage: importing it rebinds the name on ``lsbench``, so the package itself
    forwards calls (only pandas' import is deferred to the call).
    """

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        from lsbench.api import results

        return results(*args, **kwargs)


sys.modules[__name__].__class__ = _ResultsPackage
