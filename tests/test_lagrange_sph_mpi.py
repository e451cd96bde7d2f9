"""The Lagrange mesh <-> SPH coupling under MPI (issue 17): ``bar_interface`` (the pulse
crossing the welded interface) on 1-4 ranks equals the serial run -- mesh and particles
decomposed by the same generators, every field of the three sets within 1e-10 relative,
the same ids, the totals and the coupler's books to round-off."""

import math

import pytest
from mpi_helpers import assert_same_state, run_steps, serial_state, totals_of

pytestmark = pytest.mark.mpi

#: a short bar (the pulse starts 2 widths left of the interface) and enough steps for
#: its front to cross the interface (12 % of the momentum by the serial run); longer runs
#: grow the round-off of the particles' y acceleration (a field of ~1 % of the x one,
#: from the mesh pattern) past 1e-10: 30 steps, 4.5e-10 on 3 ranks
PARAMS = {"length": 0.04, "height": 0.01, "dx": 0.0025, "width": 0.005, "t_end": 1.0}
STEPS = 15


@pytest.mark.parametrize("ranks", [1, 2, 3, 4])
def test_bar_interface_under_mpi_equals_serial(ranks, tmp_path):
    ref_sets, ref_totals = serial_state("bar_interface", STEPS, **PARAMS)
    sets = [f"{k}={v}" for k, v in PARAMS.items()]
    proc, res = run_steps(ranks, "bar_interface", tmp_path / "b.npz", STEPS, sets,
                          extra=["--decompose"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in ("nodes", "elements", "particles"):
        skip = ("vertices",) if name == "elements" else ()
        assert_same_state(res[f"set_{name}"], ref_sets[name], skip=skip)
    got = totals_of(res)
    assert set(got) == set(ref_totals)
    scale = max(abs(v) for v in ref_totals.values())
    for key, value in ref_totals.items():
        assert math.isclose(got[key], value, rel_tol=1e-10, abs_tol=1e-13 * scale), key
    # the pulse reached the particles through the coupling ...
    assert got["lagrange_sph.momentum_x_to_particles"] > 0.05 * ref_totals["momentum_x"]
    # ... on sets spread over every rank (2 ranks: split at the interface; 3, 4: the
    # particles over several ranks too)
    owners = {n: set(res[f"rank_{n}"].tolist()) for n in ("nodes", "particles")}
    assert len(owners["nodes"] | owners["particles"]) == ranks, owners
    assert ranks < 3 or len(owners["particles"]) > 1, owners
