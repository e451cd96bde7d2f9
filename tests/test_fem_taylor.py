"""Taylor bar (issue 6): final length and impact-face radius against the converged
reference (TAYLOR_REFERENCE: L = 21.42 mm, R = 7.22 mm; Foulk et al. 2021 and the
Carina.jl TET15-P1 note, see pyphia_lite/scenes/fem_scenes.py), and volumetric
locking.

Coarse meshes here (n = 4 elements across the radius in 2D, 2 in 3D); the finer
runs are `slow`.  The convergence table is in docs/lagrange.md.
"""

import pytest

from pyphia_lite import scenes
from pyphia_lite.scenes.fem_scenes import TAYLOR_REFERENCE, taylor_measures

_CACHE = {}


def run(**kw):
    key = tuple(sorted(kw.items()))
    if key not in _CACHE:
        sim = scenes.create("taylor_bar", method="fem", **kw)
        sim.run()
        _CACHE[key] = (sim, taylor_measures(sim))
    return _CACHE[key]


def rel(value, name):
    return value[name] / TAYLOR_REFERENCE[name] - 1.0


def test_taylor_2d_axisymmetric_within_2_percent():
    """n = 4 (640 crossed triangles): measured L = 21.534 mm (+0.5 %), R = 7.284 mm
    (+0.9 %)."""
    sim, m = run(n=4, dim=2)
    assert sim.time == pytest.approx(80e-6)
    assert abs(rel(m, "final_length")) < 0.02
    assert abs(rel(m, "face_radius")) < 0.02
    # the bonded face stays on the wall: its radius is the contact radius
    assert m["contact_radius"] == pytest.approx(m["face_radius"])
    # the bar has stopped: almost all of its 240 J went into plastic work, and the
    # total energy is kept (the wall does no work on bonded nodes at rest)
    t = sim.totals()
    assert t["kinetic"] < 0.01 * 240.0
    assert t["internal"] > 0.9 * 240.0
    assert t["energy"] == pytest.approx(0.5 * t["mass"] * 227.0 ** 2, rel=0.02)


def test_taylor_3d_quarter_bar_within_3_percent():
    """n = 2 (480 tetrahedra, mean dilatation over the prisms): measured
    L = 21.737 mm (+1.5 %), R = 7.176 mm (-0.6 %)."""
    _, m = run(n=2, dim=3)
    assert abs(rel(m, "final_length")) < 0.03
    assert abs(rel(m, "face_radius")) < 0.03


def test_locking_without_remedy_face_radius_comes_out_low():
    """Remedy off (every quad cut along one diagonal, element pressure): the mesh
    locks in the isochoric plastic flow and the mushroom stays 22 % smaller
    (measured 5.67 mm against 7.28 mm with the mean-dilatation remedy, n = 4).
    Crossed triangles without the macro-element pressure lock partly in
    axisymmetry (7.02 mm, -3.7 %): the hoop strain makes the four dilatation
    constraints of a crossed quadrilateral independent."""
    _, on = run(n=4, dim=2)
    _, off = run(n=4, dim=2, locking="none")
    drop = 1.0 - off["face_radius"] / on["face_radius"]
    assert drop > 0.15
    assert off["face_radius"] < 0.85 * TAYLOR_REFERENCE["face_radius"]


@pytest.mark.slow
def test_taylor_2d_converged_within_2_percent():
    """n = 8 (2592 triangles): measured L = 21.476 mm (+0.3 %), R = 7.291 mm (+1.0 %)."""
    _, m = run(n=8, dim=2)
    assert abs(rel(m, "final_length")) < 0.02
    assert abs(rel(m, "face_radius")) < 0.02


@pytest.mark.slow
def test_taylor_3d_quarter_bar_finer_within_3_percent():
    """n = 4 (3840 tetrahedra): measured L = 21.536 mm (+0.5 %), R = 7.226 mm (+0.1 %)."""
    _, m = run(n=4, dim=3)
    assert abs(rel(m, "final_length")) < 0.03
    assert abs(rel(m, "face_radius")) < 0.03


@pytest.mark.slow
def test_crossed_triangles_lock_partly_in_axisymmetry():
    """Crossed triangles with their own pressures (n = 4): R = 7.02 mm, 3.7 % below
    the mean-dilatation run on the same mesh."""
    _, on = run(n=4, dim=2)
    _, crossed = run(n=4, dim=2, locking="crossed")
    assert 0.02 < 1.0 - crossed["face_radius"] / on["face_radius"] < 0.06
