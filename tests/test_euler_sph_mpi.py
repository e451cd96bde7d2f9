"""The live Euler/SPH interface under MPI: coupled_riemann (1D, the shock and the
contact through the interface, ghosts crossing into the particles and particles
leaving them) equals the serial run within 1e-10 relative, the interface's books
included, on 1-4 ranks (small: 200 cells, 80 steps); in 2D it does not yet (a strict
xfail stating what was measured)."""

import pytest
from mpi_helpers import (
    assert_same_state,
    assert_same_totals,
    run_steps,
    serial_state,
    totals_of,
)

pytestmark = pytest.mark.mpi

CASES = {"1d": ({"n": 200, "border": 0.1, "ghost": 0.1}, 80),
         "2d": ({"n": 200, "dim": 2, "rows": 4, "border": 0.1, "ghost": 0.1}, 30)}


XFAIL_2D = pytest.mark.xfail(strict=True, reason="measured: 2D on 2 ranks, after one step "
                             "the first particle column next to the ghosts differs by up to "
                             "2.4e-7 in h and density (energy 1e-11): the size of SPH's Newton "
                             "tolerance for h (h_tol = 1e-6), not yet traced; 1D agrees to 1e-10")


@pytest.mark.parametrize("ranks,case", [(1, "1d"), (2, "1d"), (3, "1d"), (4, "1d"),
                                        pytest.param(2, "2d", marks=XFAIL_2D)])
def test_coupled_riemann_under_mpi_equals_serial(ranks, case, tmp_path):
    params, steps = CASES[case]
    ref_sets, ref_totals = serial_state("coupled_riemann", steps, **params)
    sets = [f"{k}={v}" for k, v in params.items()]
    proc, res = run_steps(ranks, "coupled_riemann", tmp_path / "s.npz", steps, sets,
                          opts=["load=count"],  # (a decomposition that does not hang on timing)
                          extra=["--decompose", "--ids-change"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in ("cells", "particles"):
        assert_same_state(res[f"set_{name}"], ref_sets[name])
    got = totals_of(res)
    assert_same_totals(got, ref_totals, abs_scale=1e-12)
    assert got["interface.mass_to_particles"] > 0  # matter crossed
