"""What the library defines once, and what it leaves to the tests: helpers only tests use
live in the tests' kits (``storeutil``, ``oracles``, ``jitkit``), and why a compiled
kernel is off is said by one function, :func:`lsbench.jit.unavailable`."""

from __future__ import annotations

import os
import subprocess
import sys

from lsbench import _compiled, operators
from lsbench.control import pde
from lsbench.control.controller import ControlLaw
from lsbench.storage.store import Store


def test_helpers_only_tests_use_are_not_in_the_library() -> None:
    assert not hasattr(Store, "content_keyed_cells")  # storeutil.content_keyed_cells
    assert not hasattr(ControlLaw, "from_state")  # oracles.law_from_state
    assert not hasattr(_compiled, "cache_stats")  # jitkit.cache_stats


def test_why_a_kernel_is_off_is_written_once() -> None:
    assert not hasattr(operators, "jit_unavailable") and not hasattr(pde, "jit_unavailable")
    code = ("from lsbench import jit, operators\nfrom lsbench.control import pde\n"
            "assert operators._compiled_solve() is None and pde.compiled_kernels() is None\n"
            "print(jit.unavailable(operators.KERNELS), '|', jit.unavailable(pde.KERNELS))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True, env={**os.environ, "LSBENCH_NO_JIT": "1"}).stdout
    assert out.strip() == "LSBENCH_NO_JIT is set | LSBENCH_NO_JIT is set"
