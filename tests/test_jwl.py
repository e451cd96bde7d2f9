"""The JWL EOS of detonation products on its own: the handbook's CJ state, the principal
isentrope (closed form against the EOS integrated along de = -p dv), the CJ sonic
condition, and its C kind against the NumPy twin (also in test_eos_table.py)."""

import numpy as np
import pytest

from pyphia_lite._ffi import ffi, lib
from pyphia_lite.eos import JWL, JWL_CJ_PRESSURE, JWL_MATERIALS
from pyphia_lite.errors import InputError

NAMES = sorted(JWL_MATERIALS)


@pytest.mark.parametrize("name", NAMES)
def test_cj_state_is_the_handbooks(name):
    """The tangency of the Rayleigh line to the products' Hugoniot (from E0) gives the
    handbook's measured D and p_CJ (Dobratz & Crawford 1985) within 0.1 %."""
    eos = JWL.material(name)
    cj = eos.cj_state()
    assert cj["D"] == pytest.approx(eos.D, rel=1e-3)
    assert cj["p"] == pytest.approx(JWL_CJ_PRESSURE[name], rel=1e-3)
    # the state is on the Rayleigh line and on the Hugoniot
    assert cj["p"] == pytest.approx(eos.rho0 * cj["D"] ** 2 * (1.0 - cj["V"]), rel=1e-12)
    e_h = eos.E0 / eos.rho0 + 0.5 * cj["p"] * (1.0 - cj["V"]) / eos.rho0
    assert cj["e"] == pytest.approx(e_h, rel=1e-10)


@pytest.mark.parametrize("name", NAMES)
def test_cj_flow_is_sonic(name):
    """Chapman-Jouguet: the products leave the front at the sound speed, D = u + c, with c
    from sound_speed (an independent check of c^2 = dp/drho|_e + p omega/rho)."""
    eos = JWL.material(name)
    cj = eos.cj_state()
    c = float(eos.sound_speed(cj["rho"], cj["e"]))
    assert cj["u"] + c == pytest.approx(cj["D"], rel=2e-4)


@pytest.mark.parametrize("name", NAMES)
def test_principal_isentrope(name):
    """RK4 on de/dv = -p(rho, e) from the CJ state to V = 7 with the EOS's own pressure
    follows p_s = A e^(-R1 V) + B e^(-R2 V) + C V^-(1 + omega), and c^2 = -dp_s/dV V^2/rho0
    along it (the isentropic derivative of the closed form) is the EOS's sound speed."""
    eos = JWL.material(name)
    cj = eos.cj_state()
    v0 = 1.0 / eos.rho0
    V = np.linspace(cj["V"], 7.0, 4001)
    e = cj["e"]
    p_int = [cj["p"]]
    e_int = [e]
    f = lambda VV, ee: -eos.pressure(eos.rho0 / VV, ee) * v0  # noqa: E731  de/dV
    for a, b in zip(V[:-1], V[1:]):
        h = b - a
        k1 = f(a, e)
        k2 = f(a + h / 2, e + h / 2 * k1)
        k3 = f(a + h / 2, e + h / 2 * k2)
        k4 = f(b, e + h * k3)
        e = e + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        p_int.append(float(eos.pressure(eos.rho0 / b, e)))
        e_int.append(e)
    ps = eos.isentrope(V)
    np.testing.assert_allclose(p_int, ps, rtol=1e-9)
    dV = 1e-6
    dps = (eos.isentrope(V + dV) - eos.isentrope(V - dV)) / (2 * dV)
    c2 = -dps * V**2 / eos.rho0
    np.testing.assert_allclose(eos.sound_speed(eos.rho0 / V, np.array(e_int)) ** 2, c2,
                               rtol=1e-6)
    assert ps[-1] < 0.01 * cj["p"]  # the products expand to below 1 % of p_CJ


def test_energy_inverts_pressure_and_c_equals_numpy():
    eos = JWL.material("comp_b")
    rng = np.random.default_rng(3)
    rho = rng.uniform(150.0, 2600.0, 300)
    u = rng.uniform(1e5, 9e6, 300)
    np.testing.assert_allclose(eos.energy(rho, eos.pressure(rho, u)), u, rtol=1e-10)
    p, c = np.empty_like(rho), np.empty_like(rho)
    lib.pp_eos_eval(ffi.new("pp_eos *", eos.c_eos()),
                    ffi.cast("double *", ffi.from_buffer(rho)),
                    ffi.cast("double *", ffi.from_buffer(u)),
                    ffi.cast("double *", ffi.from_buffer(p)),
                    ffi.cast("double *", ffi.from_buffer(c)), 0, len(rho))
    np.testing.assert_allclose(p, eos.pressure(rho, u), rtol=1e-13, atol=1e-3)
    np.testing.assert_allclose(c, eos.sound_speed(rho, u), rtol=1e-13)


def test_errors_name_the_parameter():
    with pytest.raises(InputError, match="omega"):
        JWL(1717.0, 5e11, 7e9, 4.2, 1.1, 0.0)
    with pytest.raises(InputError, match="E0"):
        JWL(1717.0, 5e11, 7e9, 4.2, 1.1, 0.34).cj_state()
    with pytest.raises(InputError, match="comp_b"):
        JWL.material("tnt")
