r"""The steady symmetric collision of two plates (Birkhoff, MacDougall, Pugh & Taylor 1948,
*J. Appl. Phys.* 19, 563): the jet and slug of a planar liner, and the Pugh--Eichelberger--
Rostoker (1952) jet speed of a liner whose collapse velocity is not normal to its surface.

Contract: :func:`steady_collision` (``beta`` the collision half-angle in radians, ``v0`` the
collapse velocity normal to the plate) returns the collision-point speed, the flow speed
in its frame, the jet and slug velocities and mass fractions; :func:`per_jet_velocity` the
PER jet and slug speeds of a collapse velocity at angle ``delta`` off the normal.
The derivation is in docs/jet.md.
"""

import numpy as np

from pyphia_lite.errors import InputError


def steady_collision(beta, v0):
    r"""The steady symmetric collision of plates at half-angle :math:`\beta` collapsing at
    :math:`V_0` normal to themselves (Birkhoff et al. 1948).

    In the frame of the collision point, which moves along the axis at :math:`V_c =
    V_0/\sin\beta`, the plate flows in at :math:`V_1 = V_0\cot\beta` along itself; a
    steady flow at one pressure far from the point keeps that speed in the jet and the slug
    (Bernoulli), and mass and axial momentum balance
    :math:`m = m_j + m_s`, :math:`-m V_1\cos\beta = m_j V_1 - m_s V_1` give

    .. math:: \frac{m_j}{m} = \frac{1 - \cos\beta}{2}, \quad
              \frac{m_s}{m} = \frac{1 + \cos\beta}{2}, \quad
              V_j = V_c + V_1 = V_0\cot\frac{\beta}{2}, \quad
              V_s = V_c - V_1 = V_0\tan\frac{\beta}{2}.

    Returns
    -------
    dict
        ``collision_speed`` :math:`V_c`, ``flow_speed`` :math:`V_1`, ``jet_velocity``,
        ``slug_velocity``, ``jet_fraction``, ``slug_fraction``.
    """
    if not (0.0 < beta < 0.5 * np.pi):
        raise InputError(f"steady_collision: the half-angle beta must lie in (0, pi/2) rad, "
                         f"got {beta}")
    if not v0 > 0:
        raise InputError(f"steady_collision: the collapse velocity v0 must be > 0, got {v0}")
    vc = v0 / np.sin(beta)
    v1 = v0 / np.tan(beta)
    return {"collision_speed": vc, "flow_speed": v1, "jet_velocity": vc + v1,
            "slug_velocity": vc - v1, "jet_fraction": 0.5 * (1.0 - np.cos(beta)),
            "slug_fraction": 0.5 * (1.0 + np.cos(beta))}


def per_jet_velocity(beta, v0, delta=0.0):
    r"""The jet and slug speeds of Pugh, Eichelberger & Rostoker (1952, *J. Appl. Phys.*
    23, 532) for a collapse velocity :math:`V_0` at angle :math:`\delta` off the plate's
    normal:

    .. math:: V_j = \frac{V_0}{\sin(\beta/2)}\cos\Big(\frac{\beta}{2} - \delta\Big), \qquad
              V_s = \frac{V_0}{\cos(\beta/2)}\sin\Big(\frac{\beta}{2} - \delta\Big);

    :math:`\delta = 0` is :func:`steady_collision`."""
    vj = v0 / np.sin(0.5 * beta) * np.cos(0.5 * beta - delta)
    vs = v0 / np.cos(0.5 * beta) * np.sin(0.5 * beta - delta)
    return vj, vs
