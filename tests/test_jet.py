"""The ``jet`` scene against the steady symmetric collision (Birkhoff, MacDougall, Pugh &
Taylor 1948; docs/jet.md): the theory's own balances, and a small SPH run's jet velocity,
slug velocity and jet mass fraction, momentum and symmetry, and the snapshots' tip record.
The resolution study is benchmarks/jet.py (benchmarks/results/jet.md)."""

import h5py
import numpy as np
import pytest

from pyphia_lite.errors import InputError
from pyphia_lite.exact.jet import per_jet_velocity, steady_collision
from pyphia_lite.scenes import create
from pyphia_lite.scenes.jet_scenes import jet_fraction, jet_measures


@pytest.mark.parametrize("beta_deg", [10.0, 30.0, 45.0, 70.0])
def test_steady_collision_balances_mass_momentum_and_energy(beta_deg):
    """In the collision point's frame: mass m = m_j + m_s, axial momentum
    -m V1 cos(beta) = m_j V1 - m_s V1, kinetic energy m V1^2 = m_j V1^2 + m_s V1^2; the lab
    velocities are V_c +- V1, and PER with delta = 0 is the same collision."""
    beta, v0 = np.radians(beta_deg), 1500.0
    th = steady_collision(beta, v0)
    fj, fs = th["jet_fraction"], th["slug_fraction"]
    v1, vc = th["flow_speed"], th["collision_speed"]
    assert fj + fs == pytest.approx(1.0, rel=1e-15)
    assert fj * (th["jet_velocity"] - vc) + fs * (th["slug_velocity"] - vc) == pytest.approx(
        -v1 * np.cos(beta), rel=1e-12)
    assert th["jet_velocity"] - vc == pytest.approx(v1) and vc - th["slug_velocity"] == \
        pytest.approx(v1)
    # the plate's velocity normal to itself in the collision point's frame is zero
    assert v0 - vc * np.sin(beta) == pytest.approx(0.0, abs=1e-9)
    assert th["jet_velocity"] == pytest.approx(v0 / np.tan(0.5 * beta), rel=1e-12)
    vj, vs = per_jet_velocity(beta, v0)
    assert (vj, vs) == (pytest.approx(th["jet_velocity"]), pytest.approx(th["slug_velocity"]))
    with pytest.raises(InputError, match="beta"):
        steady_collision(np.radians(95.0), v0)


@pytest.fixture(scope="module")
def small_jet(tmp_path_factory):
    """The default collision (beta = 45 deg, V0 = 2000 m/s: V1 = 2000 m/s, half the
    copper's sound speed, subsonic) at 6 particles across a plate of 8 thicknesses."""
    out = tmp_path_factory.mktemp("jet") / "jet.h5"
    sim = create("jet", resolution=6, length=16e-3)
    p0 = (sim.particles.data["mass"]["value"][:, None]
          * np.stack([sim.particles.data["velocity"][a] for a in "xy"], 1)).sum(0)
    sim.run(0.5 * sim.t_end)
    first = (jet_measures(sim)["jet_mass"], sim.time)
    sim.run(sim.t_end, out=out, snapshots=2)
    return sim, first, p0, out


def test_small_jet_against_the_steady_collision(small_jet):
    """At 6 particles across the plate: the steady jet's and slug's velocities and the jet
    mass fraction within 20 % (measured: -15.2, +14.4, -11.9 %; benchmarks/results/jet.md:
    the errors shrink with the resolution)."""
    sim, (mj, t1), _, _ = small_jet
    th = sim.theory
    m = jet_measures(sim)
    assert m["jet_velocity"] == pytest.approx(th["jet_velocity"], rel=0.20)
    assert m["slug_velocity"] == pytest.approx(th["slug_velocity"], rel=0.20)
    assert jet_fraction(sim, mj, t1) == pytest.approx(th["jet_fraction"], rel=0.20)
    assert m["tip_x"] > m["collision_x"] and m["tip_velocity"] > th["collision_speed"]


def test_small_jet_conserves_momentum_and_symmetry(small_jet):
    sim, _, p0, _ = small_jet
    d = sim.particles.data
    m = d["mass"]["value"]
    p = (m[:, None] * np.stack([d["velocity"][a] for a in "xy"], 1)).sum(0)
    scale = m.sum() * sim.parameters["v0"]
    assert abs(p[0] - p0[0]) < 1e-10 * scale
    assert abs(p[1]) < 1e-10 * scale
    jet = d["velocity"]["x"] > sim.theory["collision_speed"]
    assert abs((m * d["coords"]["y"])[jet].sum()) < 1e-6 * m[jet].sum() * \
        sim.parameters["thickness"]


def test_snapshots_record_the_jet_tip(small_jet):
    sim, _, _, out = small_jet
    with h5py.File(out, "r") as f:
        groups = sorted(f["snapshots"])
        last = f["snapshots"][groups[-1]]
        assert "particles" in last
        tips = [f["snapshots"][g].attrs["jet_tip_x"] for g in groups]
        vt = last.attrs["jet_tip_velocity"]
        assert last.attrs["jet_mass"] > 0
    m = jet_measures(sim)
    assert tips[-1] == pytest.approx(m["tip_x"], rel=1e-12) and tips[-1] > tips[-2]
    assert vt == pytest.approx(m["tip_velocity"], rel=1e-12)


def test_jet_parameters_are_checked_by_name():
    for bad, word in ((dict(angle=95.0), "angle"), (dict(resolution=1), "resolution"),
                      (dict(liner="lead"), "liner"), (dict(drive="laser"), "drive"),
                      (dict(yield_stress=-1.0), "yield_stress")):
        with pytest.raises(InputError, match=word):
            create("jet", **bad)
