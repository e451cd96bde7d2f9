"""Noh implosion on the Lagrange mesh (issue 6, ``noh`` scene): the density plateau
behind the shock against the exact 16, the shock position against t/3, the density
ahead of the shock against 1 + t/r, and energy conservation (Noh 1987).

Measured (n rings, 5 sectors, t = 0.6; docs/lagrange.md):
n = 50: plateau 12.4, shock 0.216; n = 100: 14.3, 0.209; n = 200: 15.2, 0.204;
pre-shock density within 9.7 / 4.0 / 2.8 % of 1 + t/r; total energy kept to 3e-6.
"""

import numpy as np
import pytest

from pyphia_lite import scenes
from pyphia_lite.scenes.fem_scenes import noh_exact


def run(n):
    sim = scenes.create("noh", method="fem", n=n)
    e0 = sim.totals()["energy"]
    sim.run()
    el = sim.elements.data
    r = np.hypot(el["coords"]["x"], el["coords"]["y"])
    vol, mass = el["volume"]["value"], el["mass"]["value"]
    rho = el["density"]["value"]
    plateau = (r > 0.05) & (r < 0.17)   # behind the shock, away from the wall heating
    shocked = rho > 10.0                # between the pre-shock 4 and the post-shock 16
    ahead = (r > 0.22) & (r < 0.4)
    return {"plateau": mass[plateau].sum() / vol[plateau].sum(),
            # the shocked area of the quarter disc is pi r_s^2 / 4
            "shock": float(np.sqrt(4.0 * vol[shocked].sum() / np.pi)),
            "ahead": float(np.max(np.abs(
                mass[ahead].sum() / vol[ahead].sum()
                / np.average(noh_exact(r[ahead], sim.time), weights=vol[ahead]) - 1.0))),
            "energy": abs(sim.totals()["energy"] / e0 - 1.0), "time": sim.time}


def test_noh_exact_solution():
    assert noh_exact(0.1, 0.6) == 16.0
    assert noh_exact(0.3, 0.6) == pytest.approx(3.0)


def test_noh_plateau_and_shock_position():
    """n = 100: plateau 14.3 (-10.5 %), shock at 0.209 (+4.4 %), first order in the
    ring width; the exact values are 16 and 0.2."""
    m = run(100)
    assert m["time"] == pytest.approx(0.6)
    assert abs(m["plateau"] / 16.0 - 1.0) < 0.12
    assert abs(m["shock"] / 0.2 - 1.0) < 0.06
    assert m["ahead"] < 0.05
    assert m["energy"] < 1e-4


@pytest.mark.slow
def test_noh_converges():
    """n = 200: plateau 15.2 (-4.9 %), shock 0.204 (+2 %), each error below the
    n = 100 one."""
    coarse, fine = run(100), run(200)
    assert abs(fine["plateau"] / 16.0 - 1.0) < 0.06
    assert abs(fine["shock"] / 0.2 - 1.0) < 0.03
    assert abs(fine["plateau"] - 16.0) < abs(coarse["plateau"] - 16.0)
    assert abs(fine["shock"] - 0.2) < abs(coarse["shock"] - 0.2)
