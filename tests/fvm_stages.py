"""Helpers of the FVM stage tests (test_fvm_kernels, test_fvm_ctu): bind a mid-run Euler
simulation's stage state by hand and hold one C stage against its NumPy twin."""

import numpy as np

from pyphia_lite.methods import fvm_numpy


def close(a, b, rtol=1e-12):
    """max |a - b| within ``rtol`` of the larger magnitude of the two."""
    scale = max(np.abs(a).max(), np.abs(b).max(), 1e-300)
    return np.abs(a - b).max() <= rtol * scale


def bind_stages(sim, dt):
    """The stage state of ``sim`` over its own cells and aliens at time step ``dt``, as
    ``Euler.advance`` binds it; returns (cells with aliens, own cells)."""
    cells, st = sim.cells, sim.st
    sim._bind()
    st.cells = cells.with_aliens
    st.dt = sim._ctx.dt = dt
    return len(cells.with_aliens), cells.n_own


def stage_equal(sim, stage, begin, end, *fields, c_name=None):
    """Run the C stage ``pp_fvm_<stage>`` (or ``c_name``) and then ``fvm_numpy.<stage>``
    on [begin, end) from the same state; return the C results of the ``st`` arrays named
    by ``fields`` after asserting the twin's equal (a flux's last column, the energy, is
    compared on its own scale)."""
    st = sim.st
    getattr(sim._lib, c_name or f"pp_fvm_{stage}")(sim._ctx, begin, end)
    got = [getattr(st, f).copy() for f in fields]
    getattr(fvm_numpy, stage)(st, begin, end)
    for f, c in zip(fields, got):
        n = getattr(st, f)
        if f.startswith("flux"):
            assert close(c[:, :-1], n[:, :-1]) and close(c[:, -1], n[:, -1]), f
        else:
            assert close(c, n), f
    return got
