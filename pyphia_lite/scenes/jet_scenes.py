"""The ``jet`` scene: a planar metal liner collapsing onto its axis forms a jet and a slug.

Contract: ``jet(drive="velocity", ...)`` returns a :class:`JetSPH` (an SPH simulation of
two plates of a Mie-Grüneisen, von Mises liner, element set ``particles``) whose
snapshots carry the jet's tip position and velocity (``jet_tip_x``, ``jet_tip_velocity``)
and its mass (``jet_mass``); :func:`jet_measures` gives those and the jet and slug
velocities of the present state, to compare with
:func:`pyphia_lite.exact.jet.steady_collision` (docs/jet.md).
"""

import numpy as np

from pyphia_lite.errors import InputError
from pyphia_lite.exact.jet import steady_collision
from pyphia_lite.methods.sph import SPH
from pyphia_lite.scenes import scene

#: shear modulus and yield stress of copper (E = 117 GPa, nu = 0.35, Y = 400 MPa: the
#: taylor_bar scene's OFHC copper, Wilkins & Guinan 1973)
COPPER_STRENGTH = {"youngs_modulus": 117e9, "poisson_ratio": 0.35}


class JetSPH(SPH):
    """SPH of the ``jet`` scene: its snapshots record the jet tip and mass."""

    def snapshot_attrs(self):
        attrs = super().snapshot_attrs()
        m = jet_measures(self)
        attrs.update(jet_tip_x=m["tip_x"], jet_tip_velocity=m["tip_velocity"],
                     jet_mass=m["jet_mass"])
        return attrs


def liner_particles(beta, thickness, length, dx):
    """Lattice points of the two plates in the ``(x, y)`` plane, and their plate sign.

    The upper plate is ``s (cos b, sin b) + q (-sin b, cos b)``, ``0 < s < length``,
    ``0 < q < thickness`` (inner surfaces through the origin, opening toward +x); the lower
    its mirror in ``y = 0``.  Returns ``(x, side)``, ``side`` +1 (upper) or -1 (lower)."""
    ns = max(int(round(length / dx)), 1)
    nq = max(int(round(thickness / dx)), 1)
    s, q = np.meshgrid((np.arange(ns) + 0.5) * dx, (np.arange(nq) + 0.5) * dx, indexing="ij")
    s, q = s.ravel(), q.ravel()
    c, sn = np.cos(beta), np.sin(beta)
    up = np.stack([s * c - q * sn, s * sn + q * c], 1)
    down = up * (1.0, -1.0)
    return np.concatenate([up, down]), np.concatenate([np.ones(len(s)), -np.ones(len(s))])


def jet_measures(sim):
    """The jet and slug of the present state (collective under MPI).

    Jet: particles moving along the axis faster than the collision point
    (``v_x > V_c``; the plates themselves move at ``V0 sin(beta) < V_c``); slug: the
    slower ones behind it.  The velocities are those of the material that went through
    the collision in the second half of the run, the steady part: it left the point at
    ``V_1`` in the point's frame, so it lies within ``V_1 t/2`` of it; two thicknesses
    next to the point (where the flow turns) are left out.  Returns ``jet_mass`` (all
    of the jet), ``jet_velocity`` and ``slug_velocity`` (mass-weighted mean ``v_x`` of
    the steady jet, ``x_c + 2T < x < x_c + V_1 t/2``, and slug, ``x_c - V_1 t/2 < x <
    x_c - 2T``), ``tip_x`` (the largest ``x`` of the jet), ``tip_velocity`` (``v_x`` of
    that particle) and ``collision_x`` (``x_c = V_c t``).
    """
    th = sim.theory
    d = sim.particles.data
    x, vx, m = d["coords"]["x"], d["velocity"]["x"], d["mass"]["value"]
    xc = th["collision_speed"] * sim.time
    T = sim.parameters["thickness"]
    jet = vx > th["collision_speed"]
    reach = 0.5 * th["flow_speed"] * sim.time
    free = jet & (x > xc + 2.0 * T) & (x < xc + reach)
    slug = ~jet & (x < xc - 2.0 * T) & (x > xc - reach)
    red = sim.reducer
    mj, ms = red.sum(float(m[jet].sum())), red.sum(float(m[slug].sum()))
    mf = red.sum(float(m[free].sum()))
    pj = red.sum(float((m * vx)[free].sum()))
    psl = red.sum(float((m * vx)[slug].sum()))
    tip_local = float(x[jet].max()) if jet.any() else -np.inf
    tip = red.max(tip_local)
    v_tip_local = float(vx[jet][np.argmax(x[jet])]) if jet.any() and tip_local == tip \
        else -np.inf
    v_tip = red.max(v_tip_local)
    nan = float("nan")
    return {"jet_mass": mj, "jet_velocity": pj / mf if mf > 0 else nan,
            "slug_velocity": psl / ms if ms > 0 else nan,
            "tip_x": tip if np.isfinite(tip) else nan,
            "tip_velocity": v_tip if np.isfinite(v_tip) else nan, "collision_x": xc}


def jet_fraction(sim, mass_before, time_before):
    """The jet's share of the liner mass entering the collision between ``time_before``
    (when the jet held ``mass_before``) and now: ``dM_j / (2 m' V_1 dt)``, ``m'`` the mass
    per unit length of one plate and ``V_1`` the inflow speed in the collision point's
    frame (the steady flux, free of the start's transient)."""
    dm = jet_measures(sim)["jet_mass"] - mass_before
    return dm / (2.0 * sim.line_mass * sim.theory["flow_speed"] * (sim.time - time_before))


@scene("jet", units="SI")
def jet(drive="velocity", angle=45.0, v0=2000.0, thickness=2.0e-3, length=None,
        resolution=8, liner="copper", yield_stress=400e6, alpha=0.5, t_end=None, cfl=0.3,
        backend="c"):
    """A planar copper liner collapsing onto its axis forms a cumulative jet and a slug.

    ``drive=velocity``: two plates at the half-angle ``angle`` to the axis start with the
    collapse velocity ``v0`` normal to their surfaces -- the steady symmetric collision of
    Birkhoff, MacDougall, Pugh & Taylor (1948), planar (``dim=2``), whose jet velocity
    :math:`V_0\\cot(\\beta/2)`, slug velocity :math:`V_0\\tan(\\beta/2)` and jet mass
    fraction :math:`(1 - \\cos\\beta)/2` :func:`pyphia_lite.exact.jet.steady_collision`
    gives (docs/jet.md).  The collision is subsonic (a coherent jet forms) when the inflow
    speed :math:`V_0\\cot\\beta` in the collision point's frame is below the liner's
    sound speed.  The liner is Mie-Grüneisen (LASL Hugoniot, Meyers 1994) with von Mises
    plasticity; the element set is ``particles``; ``--plot`` colours them by speed; every
    snapshot records ``jet_tip_x``, ``jet_tip_velocity`` and ``jet_mass``.

    Parameters
    ----------
    drive : str [-]
        ``velocity`` (the prescribed collapse velocity; the explosive drive is not in this
        scene yet).
    angle : float [deg]
        Collision half-angle beta between each plate and the axis.
    v0 : float [m/s]
        Collapse velocity, normal to the plates.
    thickness : float [m]
        Thickness of each plate.
    length : float [m]
        Length of each plate; default 12 thicknesses.
    resolution : int [-]
        Particles across the thickness.
    liner : str [-]
        Liner material: ``copper`` or ``aluminium`` (Mie-Grüneisen parameters).
    yield_stress : float [Pa]
        Von Mises yield stress of the liner (0: a fluid liner).
    alpha : float [-]
        Artificial viscosity.
    t_end : float [s]
        End time; default the time the collision point takes to consume 70 % of the plates.
    cfl : float [-]
        Courant number of the time step.
    %(backend)s
    """
    from pyphia_lite.eos import MIE_GRUNEISEN_MATERIALS, MieGruneisen
    from pyphia_lite.eos_elastic import shear_modulus
    from pyphia_lite.scenes.lagrange_sph_scenes import solid_particles
    from pyphia_lite.strength import VonMises

    if drive != "velocity":
        raise InputError(f"jet: parameter drive must be 'velocity' (the explosive drive is "
                         f"not implemented in this scene yet), got {drive!r}")
    if not 0.0 < angle < 90.0:
        raise InputError(f"jet: parameter angle (the half-angle, degrees) must lie in (0, 90),"
                         f" got {angle}")
    if not (v0 > 0 and thickness > 0):
        raise InputError(f"jet: parameters v0 and thickness must be > 0, got v0={v0}, "
                         f"thickness={thickness}")
    if int(resolution) != resolution or resolution < 2:
        raise InputError(f"jet: parameter resolution must be an integer >= 2, got "
                         f"{resolution}")
    if liner not in ("copper", "aluminium"):
        raise InputError(f"jet: parameter liner must be 'copper' or 'aluminium', got "
                         f"{liner!r}")
    params = dict(drive=drive, angle=angle, v0=v0, thickness=thickness, length=length,
                  resolution=resolution, liner=liner, yield_stress=yield_stress, alpha=alpha,
                  t_end=t_end, cfl=cfl, backend=backend)
    beta = np.radians(angle)
    length = 12.0 * thickness if length is None else float(length)
    if not length > 2.0 * thickness:
        raise InputError(f"jet: parameter length must exceed 2 thicknesses, got {length}")
    theory = steady_collision(beta, v0)
    t_end = 0.7 * length / theory["flow_speed"] if t_end is None else float(t_end)
    dx = thickness / int(resolution)
    x, side = liner_particles(beta, thickness, length, dx)
    mat = MIE_GRUNEISEN_MATERIALS[liner]
    eos = MieGruneisen(**mat)
    if liner == "copper":
        G = shear_modulus(COPPER_STRENGTH["youngs_modulus"], COPPER_STRENGTH["poisson_ratio"])
    else:
        from pyphia_lite.scenes.lagrange_sph_scenes import AL_POISSON, AL_YOUNG

        G = shear_modulus(AL_YOUNG, AL_POISSON)
    if yield_stress < 0:
        raise InputError(f"jet: parameter yield_stress must be >= 0, got {yield_stress}")
    # no yield stress: a fluid liner (no deviatoric stress at all), as the theory's
    strength = VonMises(G, yield_stress) if yield_stress > 0 else None
    p, sp = solid_particles(x, dx, density=mat["rho0"], eos=eos, G=G if strength else 0.0,
                            dim=2, alpha=alpha, strength=strength)
    d = p.data
    d["velocity"]["x"] = v0 * np.sin(beta)
    d["velocity"]["y"] = -side * v0 * np.cos(beta)
    sim = JetSPH(p, eos=eos, params=sp, cfl=cfl, t_end=t_end, backend=backend, scene="jet",
                 parameters=params, strength=strength)
    sim.parameters.update(length=length, t_end=t_end)
    sim.plot_field = "|velocity|"
    sim.theory = theory
    sim.line_mass = mat["rho0"] * thickness  # kg/m per unit depth, one plate
    sim.initial_spacing = dx
    return sim
