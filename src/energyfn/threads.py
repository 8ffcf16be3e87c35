"""One BLAS thread per busy core, CasADi's own BLAS included.

CasADi's LAPACK plugins (``lapacklu``, ``lapackqr``: the dense LU of every equilibrium
Newton step, and of the reduced flow above 12 devices, C14) link the OpenBLAS CasADi bundles,
``libcasadi-tp-openblas``, which threadpoolctl does not recognise: inside
``threadpool_limits(1)`` it still ran two threads (a 786 x 786 LU: the same wall time with
2 threads as with 1, twice the CPU), competing with any other busy process on the cores
(the in-process part of a screen, the benchmarks; Dask's workers are started with
``OPENBLAS_NUM_THREADS=1``).
:func:`limit` loads that plugin, teaches threadpoolctl the library, then limits every BLAS
it knows.
"""

from __future__ import annotations

from functools import cache


@cache
def _register() -> None:
    """Once per process."""
    import casadi as ca
    import threadpoolctl

    class CasadiOpenBLAS(threadpoolctl.OpenBLASController):
        """The OpenBLAS CasADi ships (same API, its own file name)."""

        filename_prefixes = ("libcasadi-tp-openblas",)

    threadpoolctl.register(CasadiOpenBLAS)
    # load the library now (a 1 x 1 solver: loading the plugin by name warns when it is
    # loaded already), so that the limit below sees it
    ca.Linsol("energyfn_blas_probe", "lapacklu", ca.Sparsity.dense(1, 1))


_CONTROLLER: list = [None, -1]     # (threadpoolctl controller, len(sys.modules) then)


def limit(n: int = 1):
    """``threadpool_limits(n)`` over every BLAS loaded, CasADi's bundled OpenBLAS included
    (a context manager). The libraries are looked up again only after a module import (the
    look-up cost 2-3 ms per call: 3 % of a 14-bus screen's contingency)."""
    import sys

    from threadpoolctl import ThreadpoolController

    _register()
    if _CONTROLLER[1] != len(sys.modules):
        _CONTROLLER[0] = ThreadpoolController()
        _CONTROLLER[1] = len(sys.modules)
    return _CONTROLLER[0].limit(limits=n)


__all__ = ["limit"]
