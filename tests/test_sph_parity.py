"""C loops of csrc/sph.c against their NumPy twins (pyphia_lite/methods/sph_numpy.py).

A random particle set (with boundary ghosts as aliens) is built twice, once per
backend; the initial density, EOS and forces and then a few KDK steps must agree
to round-off in every field."""

import numpy as np
import pytest

from pyphia_lite.data import Storage
from pyphia_lite.data.types import make_dtype
from pyphia_lite.eos import IdealGas, Tait
from pyphia_lite.methods import sph_numpy
from pyphia_lite.methods.sph import SPH, Boundary, SPHParameters, particle_fields, symmetrize


def random_particles(dim, params, eos, solid=False, n_side=None, seed=0):
    n_side = n_side or {1: 60, 2: 12, 3: 6}[dim]
    rng = np.random.default_rng(seed)
    axis = (np.arange(n_side) + 0.5) / n_side
    grid = np.stack([g.ravel() for g in np.meshgrid(*[axis] * dim, indexing="ij")], axis=1)
    grid += rng.uniform(-0.15, 0.15, grid.shape) / n_side
    p = Storage(make_dtype(particle_fields(dim, params, eos, solid)), len(grid))
    d = p.data
    for k, a in enumerate("xyz"[:dim]):
        d["coords"][a] = grid[:, k]
        d["velocity"][a] = rng.normal(0, 0.3, len(grid))
    d["mass"]["value"] = rng.uniform(0.8, 1.2, len(grid)) / len(grid)
    d["density"]["value"] = 1.0
    d["energy"]["value"] = rng.uniform(1.0, 2.0, len(grid))
    if solid:
        for c in d.dtype["stress_dev"].names:
            d["stress_dev"][c] = rng.normal(0, 0.05, len(grid))
    return p


CASES = [
    (1, dict(kernel_name="cubic")),
    (2, dict(kernel_name="wendland_c2")),
    (3, dict(kernel_name="wendland_c4")),
    (2, dict(kernel_name="cubic", formulation="contact")),
    (1, dict(kernel_name="wendland_c4", formulation="contact", alpha_max=0.0)),
    (3, dict(kernel_name="cubic", formulation="contact", riemann="acoustic")),
    (2, dict(kernel_name="cubic", formulation="contact", reconstruct=False, riemann_iters=0)),
    (2, dict(kernel_name="cubic", switch="cullen_dehnen")),
    (3, dict(kernel_name="cubic", switch="cullen_dehnen", gradh=False, alpha_min=0.0)),
    (2, dict(kernel_name="cubic", continuity=True)),
    (2, dict(kernel_name="cubic", formulation="contact", continuity=True)),
]


def build(dim, kw, backend, solid=False, boundary="periodic"):
    params = SPHParameters(**kw)
    eos = Tait(1.0, 2.0, 1.0) if solid else IdealGas(1.4)
    p = random_particles(dim, params, eos, solid)
    b = [Boundary(k, boundary, 0.0, 1.0) for k in range(dim)]
    return SPH(p, eos=eos, params=params, boundaries=b, t_end=1.0, backend=backend)


def assert_same(a, b, rtol=1e-10):
    da, db = a.particles.data, b.particles.data
    assert da.dtype == db.dtype
    for name in da.dtype.names:
        comps = da.dtype[name].names or [None]
        for c in comps:
            x = da[name][c] if c else da[name]
            y = db[name][c] if c else db[name]
            scale = max(np.abs(x).max(), 1e-300)
            np.testing.assert_allclose(x, y, rtol=rtol, atol=rtol * scale,
                                       err_msg=f"field {name}.{c}")


@pytest.mark.parametrize("dim,kw", CASES)
@pytest.mark.parametrize("boundary", ["periodic", "wall"])
def test_gas_parity(dim, kw, boundary):
    c = build(dim, kw, "c", boundary=boundary)
    n = build(dim, kw, "numpy", boundary=boundary)
    assert c.particles.n_alien > 0  # ghosts are in play
    assert_same(c, n)
    for _ in range(3):
        dt = c.next_dt()
        assert dt == pytest.approx(n.next_dt(), rel=1e-12)
        c.step(dt)
        n.step(dt)
    assert_same(c, n, rtol=1e-9)


@pytest.mark.parametrize("art", [0.0, 0.3])
def test_solid_parity(art):
    kw = dict(continuity=True, alpha_min=1.0, alpha_max=0.0, alpha_u=0.0, shear_modulus=0.5,
              art_eps=art, art_dx=1.0 / 12)
    c = build(2, kw, "c", solid=True, boundary="wall")
    n = build(2, kw, "numpy", solid=True, boundary="wall")
    assert_same(c, n)
    for _ in range(3):
        dt = c.next_dt()
        c.step(dt)
        n.step(dt)
    assert_same(c, n, rtol=1e-9)
    assert np.abs(c.particles.data["stress_rate"]["xy"]).max() > 0


def test_symmetrize_parity_and_union():
    from pyphia_lite.neighbors import neighbor_list

    rng = np.random.default_rng(3)
    x = rng.random((400, 2))
    r = rng.uniform(0.02, 0.12, 400)
    gl = neighbor_list(x, r, include_self=True)
    n_own = 300
    oc, ic = symmetrize(gl.offsets, gl.indices, n_own, backend="c")
    on, inn = sph_numpy.symmetrize(gl.offsets, gl.indices, n_own)
    np.testing.assert_array_equal(oc, on)
    np.testing.assert_array_equal(ic, inn)
    # brute force: j in row i iff |x_i - x_j| < max(r_i, r_j)
    d = np.sqrt(((x[:n_own, None, :] - x[None, :, :]) ** 2).sum(-1))
    want = d < np.maximum(r[:n_own, None], r[None, :])
    for i in range(n_own):
        np.testing.assert_array_equal(ic[oc[i]:oc[i + 1]], np.flatnonzero(want[i]))



@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("wide", [None, 2.0, 1e9])
@pytest.mark.parametrize("backend", ["c", "numpy"])
def test_symmetric_list_with_a_few_wide_points(dim, wide, backend):
    """The symmetric list of a blast-like set (a few points with 4-9 times the others'
    radius) is the brute-force one whichever route builds it: the capped cell search
    with direct rows for the wide points (wide=2), one symmetric search (wide=1e9) or
    the default's choice; aliens (rows >= n_own) are columns only."""
    from pyphia_lite.methods.sph import symmetric_list

    rng = np.random.default_rng(7)
    n, n_own = 1500, 1300
    x = rng.random((n, dim))
    r = np.full(n, 0.06 if dim == 2 else 0.12)
    wide_pts = rng.choice(n, 12, replace=False)        # own and alien ones
    r[wide_pts] *= rng.uniform(4.0, 9.0, 12)
    off, idx = symmetric_list(x, r, n_own, wide=wide, backend=backend)
    assert len(off) == n_own + 1
    d = np.sqrt(((x[:n_own, None, :] - x[None, :, :]) ** 2).sum(-1))
    want = d < np.maximum(r[:n_own, None], r[None, :])
    for i in range(n_own):
        np.testing.assert_array_equal(idx[off[i]:off[i + 1]], np.flatnonzero(want[i]))

@pytest.mark.parametrize("backend", ["c", "numpy"])
@pytest.mark.parametrize("dim,boundary", [(1, "wall"), (2, "wall"), (2, "periodic"),
                                          (3, "periodic")])
def test_ghost_gather_equals_rebuilt_ghosts(dim, boundary, backend):
    """Ghosts refreshed in place through the kept index map equal the ghosts built
    afresh (mirrored or shifted copies, corner images included) in every field."""
    sim = build(dim, CASES[0][1], backend, boundary=boundary)
    for _ in range(2):
        sim.step(sim.next_dt())
    assert sim._ghost_map is not None
    sim.refresh_aliens("particles")           # the in-place gather
    fast = sim.particles.aliens.data.copy()
    sim._ghost_map = None
    sim.refresh_aliens("particles")           # a full rebuild of the ghost set
    full = sim.particles.aliens.data
    assert len(full) > 0
    np.testing.assert_array_equal(fast["id"], full["id"])
    for name in full.dtype.names:
        np.testing.assert_array_equal(fast[name], full[name], err_msg=name)


def test_two_shock_riemann_pairs_match_the_exact_solver_where_both_waves_are_shocks():
    """The pairwise Riemann problem of contact SPH (``sph_numpy.pair_riemann``, the C
    ``pair_riemann``'s twin) against ``pyphia_lite.exact.riemann`` where both waves are
    shocks, on which the two-shock sides are the ideal gas's Rankine-Hugoniot curves:
    P* to 1e-9 after 4 Newton steps and to 1e-3 after the default 1 (measured 3.4e-4;
    2.2e-2 for the closed-form start alone; pressure ratios 1 to 1e8, Mach up to
    ~800); the acoustic sides miss a strong shock into cold gas by
    orders of magnitude, and U* comes out exactly antisymmetric in the pair."""
    from pyphia_lite.exact.riemann import RiemannSolution

    gamma = 5.0 / 3.0
    states = [((1.0, 1.0, 1e-6), (1.0, -1.0, 1e-6)), ((4.0, 0.0, 1.33), (1.0, -1.0, 1e-6)),
              ((1.0, 0.5, 1.0), (1.0, -0.5, 1.0)), ((1.0, 3.0, 1.0), (0.125, 0.0, 0.1)),
              ((1e-3, 0.0, 1e3), (1.0, -50.0, 1e-5)), ((0.5, 1.0, 0.2), (2.0, -2.0, 1.0))]
    L = np.array([s[0] for s in states])
    R = np.array([s[1] for s in states])
    exact = np.array([RiemannSolution(a, b, gamma, 0.5).p_star for a, b in states])
    assert np.all(exact > np.maximum(L[:, 2], R[:, 2]))  # both waves are shocks
    c = lambda s: np.sqrt(gamma * s[:, 2] / s[:, 0])  # noqa: E731
    for kw, tol in ((dict(riemann_iters=4), 1e-9), (dict(), 1e-3)):
        params = SPHParameters(formulation="contact", **kw).with_eos(IdealGas(gamma))
        Ps, Us = sph_numpy.pair_riemann(params, L[:, 2], R[:, 2], L[:, 1], R[:, 1],
                                        L[:, 0], R[:, 0], c(L), c(R))
        np.testing.assert_allclose(Ps, exact, rtol=tol)
        Ps2, Us2 = sph_numpy.pair_riemann(params, R[:, 2], L[:, 2], -R[:, 1], -L[:, 1],
                                          R[:, 0], L[:, 0], c(R), c(L))
        np.testing.assert_array_equal(Us2, -Us)
        np.testing.assert_array_equal(Ps2, Ps)
    acoustic = SPHParameters(formulation="contact", riemann="acoustic")
    Pa, _ = sph_numpy.pair_riemann(acoustic, L[:2, 2], R[:2, 2], L[:2, 1], R[:2, 1],
                                   L[:2, 0], R[:2, 0], c(L[:2]), c(R[:2]))
    assert np.all(Pa < 0.01 * exact[:2]), (Pa, exact[:2])
