"""One BLAS thread per worker, CasADi's bundled OpenBLAS included (energyfn.threads)."""

from threadpoolctl import threadpool_info

from energyfn.threads import limit


def _casadi_blas():
    return [i for i in threadpool_info() if "libcasadi-tp-openblas" in i["filepath"]]


def test_limit_reaches_the_openblas_casadi_ships():
    with limit(1):              # loads the plugin and its library
        pass
    before = _casadi_blas()[0]["num_threads"]
    with limit(1):
        inside = _casadi_blas()
        others = [i["num_threads"] for i in threadpool_info()]
    # the LAPACK plugin's own OpenBLAS is loaded and seen, and held to one thread with
    # every other BLAS (threadpoolctl alone does not know its file name)
    assert len(inside) == 1 and inside[0]["num_threads"] == 1
    assert set(others) == {1}
    # and the limit is lifted afterwards (threadpoolctl restores what it found)
    assert _casadi_blas()[0]["num_threads"] == before
