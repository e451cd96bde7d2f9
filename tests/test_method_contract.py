"""The method contract (pyphia_lite/simulation.py, docs/design.md): what a coupler may ask
of SPH, Euler and Lagrange alike -- sample, external sources, advance by an outer clock,
elements_changed -- held to exact answers where the method's own interpolation and time
integration are exact, and to a measured order where they converge."""

import numpy as np
import pytest

from pyphia_lite import scenes
from pyphia_lite.data import Storage
from pyphia_lite.data.types import make_dtype
from pyphia_lite.eos import IdealGas
from pyphia_lite.eos_elastic import LinearElastic
from pyphia_lite.errors import InputError
from pyphia_lite.mesh import simplex as meshes
from pyphia_lite.methods.euler import Euler, cartesian_cells
from pyphia_lite.methods.lagrange import Lagrange
from pyphia_lite.methods.sph import SPH, Boundary, SPHParameters, particle_fields
from pyphia_lite.strength import Elastic

BACKENDS = ["c", "numpy"]


def same(a, b):
    """Two record arrays equal to the last bit, field by field (padding ignored)."""
    if a.dtype.names:
        return a.dtype.names == b.dtype.names and all(same(a[f], b[f]) for f in a.dtype.names)
    return a.shape == b.shape and np.ascontiguousarray(a).tobytes() == \
        np.ascontiguousarray(b).tobytes()


def lattice_sph(n, dim, energy=None, backend="c", **options):
    """A gas at rest on a periodic lattice of n^dim particles in the unit box."""
    params = SPHParameters()
    eos = IdealGas(1.4)
    ax = (np.arange(n) + 0.5) / n
    X = np.stack([g.ravel() for g in np.meshgrid(*[ax] * dim, indexing="ij")], axis=1)
    p = Storage(make_dtype(particle_fields(dim, params, eos)), len(X))
    d = p.data
    for k, a in enumerate("xyz"[:dim]):
        d["coords"][a] = X[:, k]
    d["mass"]["value"] = 1.0 / len(X)
    d["density"]["value"] = 1.0
    d["energy"]["value"] = 1.0 if energy is None else energy(X)
    return SPH(p, eos=eos, params=params, t_end=1.0, backend=backend,
               boundaries=[Boundary(k, "periodic", 0.0, 1.0) for k in range(dim)], **options)


def linear(X, a, b):
    return a + X @ np.asarray(b[: X.shape[1]], dtype=float)


def linear_euler(dim, backend, n):
    cells = cartesian_cells((n,) * dim, 0.0, 1.0)
    d = cells.data
    X = np.stack([d["coords"][a] for a in "xyz"[:dim]], axis=1)
    d["density"]["value"] = linear(X, 1.0, [0.1, 0.05, -0.03])
    d["pressure"]["value"] = linear(X, 2.0, [-0.2, 0.1, 0.07])
    for k, a in enumerate("xyz"[:dim]):
        d["velocity"][a] = linear(X, 0.1 * k, [0.3, -0.1, 0.2])
    return Euler(cells, materials=IdealGas(1.4), lower=0.0, upper=1.0, scheme="hllc-mc",
                 backend=backend)


def lagrange_block(dim, backend, velocity=None, n=5):
    mesh = meshes.rectangle(1.0, 1.0, n, n)
    mode = "plane_strain"
    if dim == 3:
        mesh, mode = meshes.extrude(mesh, 1.0, 3), "3d"
    return Lagrange(mesh, mode=mode, density=1000.0, eos=LinearElastic(1e9, 1000.0),
                    strength=Elastic(1e8), velocity=velocity, backend=backend, locking="none")


# ---- sample -----------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("dim, n", [(1, 40), (2, 16), (3, 8)])
def test_euler_sample_is_exact_for_linear_fields_inside(dim, n, backend):
    """The limited reconstruction keeps a linear slope (backward = forward difference):
    density, pressure and velocity come back exact in the interior."""
    sim = linear_euler(dim, backend, n)
    h = 1.0 / n
    P = np.random.default_rng(0).uniform(2.5 * h, 1.0 - 2.5 * h, (200, dim))
    s = sim.sample(P, ["density", "pressure", "velocity", "energy", "size"])
    np.testing.assert_allclose(s["density"], linear(P, 1.0, [0.1, 0.05, -0.03]), rtol=1e-14)
    np.testing.assert_allclose(s["pressure"], linear(P, 2.0, [-0.2, 0.1, 0.07]), rtol=1e-14)
    assert s["velocity"].shape == (200, dim)
    for k in range(dim):
        np.testing.assert_allclose(s["velocity"][:, k], linear(P, 0.1 * k, [0.3, -0.1, 0.2]),
                                   rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(s["energy"], s["pressure"] / (0.4 * s["density"]), rtol=1e-14)
    np.testing.assert_array_equal(s["size"], h)  # another field: the cell's value


def test_euler_sample_first_order_is_piecewise_constant_and_outside():
    cells = cartesian_cells((10,), 0.0, 1.0)
    cells.data["density"]["value"] = 1.0 + cells.data["coords"]["x"]
    cells.data["pressure"]["value"] = 1.0
    sim = Euler(cells, materials=IdealGas(1.4), lower=0.0, upper=1.0, scheme="hll-o1")
    s = sim.sample([[0.41], [0.49]], "density")
    np.testing.assert_array_equal(s["density"], 1.45)
    with pytest.raises(InputError, match=r"point 1 at \[1.2\] lies outside"):
        sim.sample([[0.5], [1.2]], "density")
    s = sim.sample([[0.5], [1.2]], ["density"], outside="nan")
    assert np.isfinite(s["density"][0]) and np.isnan(s["density"][1])
    with pytest.raises(InputError, match="no field 'temperature'"):
        sim.sample([[0.5]], "temperature")


def test_euler_sample_on_a_face_takes_the_cell_of_lowest_id_whatever_the_row_order():
    """A point on a face lies in both cells: the one of lowest id gives its value, also
    when the rows are not in id order (a rank's cells under MPI), so that serial and
    parallel runs sample alike."""
    cells = cartesian_cells((10,), 0.0, 1.0)
    cells.data["density"]["value"] = 1.0 + cells.data["coords"]["x"]
    cells.data["pressure"]["value"] = 1.0
    rows = cells.data.copy()
    cells.data[:] = rows[::-1]  # the same cells (and ids), in reverse row order
    sim = Euler(cells, materials=IdealGas(1.4), lower=0.0, upper=1.0, scheme="hll-o1")
    s = sim.sample([[0.5], [0.3]], "density")
    np.testing.assert_allclose(s["density"], [1.45, 1.25], rtol=1e-14)  # cells 4 and 2


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("dim", [2, 3])
def test_lagrange_sample_is_exact_for_linear_node_fields(dim, backend):
    """Shape functions reproduce a linear node field; element fields are constant."""
    sim = lagrange_block(dim, backend)
    X = sim.node_coords()
    A = np.arange(dim * dim).reshape(dim, dim) * 0.1 + 0.3
    for k, a in enumerate("xyz"[:dim]):
        sim.nodes.data["velocity"][a] = X @ A[k] + 0.5
    sim.elements.data["density"]["value"] = 1000.0 + np.arange(len(sim.elements))
    P = np.random.default_rng(1).uniform(0.0, 1.0, (300, dim))
    s = sim.sample(P, ["velocity", "coords", "density"])
    np.testing.assert_allclose(s["velocity"], P @ A.T + 0.5, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(s["coords"], P, atol=1e-15)
    assert set(s["density"]) <= set(sim.elements.data["density"]["value"])
    out = sim.sample(np.full((2, dim), 2.0), "velocity", outside="nan")["velocity"]
    assert np.isnan(out).all()
    with pytest.raises(InputError, match="outside every own element"):
        sim.sample(np.full((1, dim), -1.0), "velocity")


@pytest.mark.parametrize("dim, ns", [(1, (32, 64, 128)), (2, (16, 32, 64)), (3, (8, 16))])
def test_sph_sample_converges_for_smooth_fields(dim, ns):
    """Shepard-normalised kernel sums of f = 1 + 0.2 prod sin(2 pi x) on a periodic
    lattice: the L1 error at random points falls at second order (measured 1.99/1.99
    in 1D, 1.96/1.99 in 2D, 1.81 in 3D from 8^3 to 16^3)."""
    def f(X):
        return 1.0 + 0.2 * np.prod(np.sin(2 * np.pi * X), axis=1)

    P = np.random.default_rng(2).uniform(0.0, 1.0, (500, dim))
    errors = [np.abs(lattice_sph(n, dim, f).sample(P, "energy")["energy"] - f(P)).mean()
              for n in ns]
    orders = [np.log(errors[k] / errors[k + 1]) / np.log(ns[k + 1] / ns[k])
              for k in range(len(ns) - 1)]
    assert min(orders) > 1.75, (errors, orders)


def test_sph_sample_constant_exact_vectors_and_outside():
    sim = lattice_sph(10, 2)
    d = sim.particles.data
    d["velocity"]["x"], d["velocity"]["y"] = 0.25, -0.5
    P = np.random.default_rng(3).uniform(0.0, 1.0, (50, 2))
    s = sim.sample(P, ["velocity", "energy"])
    np.testing.assert_allclose(s["velocity"], np.tile([0.25, -0.5], (50, 1)), rtol=1e-14)
    np.testing.assert_allclose(s["energy"], 1.0, rtol=1e-14)
    with pytest.raises(InputError, match="outside the support of every particle"):
        sim.sample([[3.0, 3.0]], "energy")
    assert np.isnan(sim.sample([[3.0, 3.0]], "energy", outside="nan")["energy"]).all()


def test_sampling_between_steps_changes_nothing():
    """A coupler samples between steps: the run is the same, bit for bit."""
    runs = []
    for sample in (False, True):
        sims = [scenes.create("riemann", method="sph", n=100, t_end=0.02),
                scenes.create("riemann", method="fvm", n=50, t_end=0.02),
                lagrange_block(2, "c", velocity=(30.0, 0.0))]
        for sim in sims:
            for _ in range(5):
                if sample:
                    lo = sim.node_coords().min(axis=0) if isinstance(sim, Lagrange) else 0.2
                    sim.sample(np.full((3, sim.sets[next(iter(sim.sets))].dim), lo + 0.3),
                               "velocity")
                sim.step(sim.stable_dt())
        runs.append([s.data.copy() for sim in sims for s in sim.sets.values()])
    assert all(same(a, b) for a, b in zip(*runs))


# ---- external sources -------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_sph_constant_acceleration_is_ballistic(backend):
    g = np.array([0.3, -0.2])
    sim = lattice_sph(12, 2, backend=backend)
    d = sim.particles.data
    d["velocity"]["x"] = 0.1
    x0 = np.stack([d["coords"]["x"], d["coords"]["y"]], axis=1).copy()
    t0, t = sim.totals(), 0.0
    for _ in range(10):
        sim.add_external("particles", "acceleration", g)
        t += sim.step()
    t1 = sim.totals()
    v = np.stack([d["velocity"]["x"], d["velocity"]["y"]], axis=1)
    x = np.stack([d["coords"]["x"], d["coords"]["y"]], axis=1)
    v0 = np.array([0.1, 0.0])
    np.testing.assert_allclose(v, np.broadcast_to(v0 + g * t, v.shape), atol=1e-14)
    np.testing.assert_allclose(x, x0 + v0 * t + 0.5 * g * t * t, atol=1e-14)
    for k, a in enumerate("xy"):
        assert abs(t1[f"momentum_{a}"] - t0[f"momentum_{a}"] - t1["mass"] * g[k] * t) < 1e-15
    assert t1["external_work"] > 0
    assert abs(t1["energy"] - t0["energy"] - t1["external_work"]) < 1e-15
    # the stored accelerations are the internal ones: a step without sources is free
    vx = d["velocity"]["x"].copy()
    sim.step()
    np.testing.assert_allclose(d["velocity"]["x"], vx, atol=1e-15)


@pytest.mark.parametrize("backend", BACKENDS)
def test_euler_constant_acceleration_and_power(backend):
    g = np.array([0.3, -0.2])
    cells = cartesian_cells((10, 10), 0.0, 1.0)
    cells.data["density"]["value"] = 1.3
    cells.data["pressure"]["value"] = 1.0
    cells.data["velocity"]["x"] = 0.1
    sim = Euler(cells, materials=IdealGas(1.4), lower=0.0, upper=1.0, boundary="periodic",
                backend=backend)
    t0, t = sim.totals(), 0.0
    for _ in range(10):
        sim.add_external("cells", "acceleration", g)
        sim.add_external("cells", "power", np.full(100, 0.01))
        t += sim.step()
    t1, d = sim.totals(), sim.cells.data
    np.testing.assert_allclose(d["velocity"]["x"], 0.1 + g[0] * t, atol=1e-15)
    np.testing.assert_allclose(d["velocity"]["y"], g[1] * t, atol=1e-15)
    for k, a in enumerate("xy"):
        assert abs(t1[f"momentum_{a}"] - t0[f"momentum_{a}"] - t1["mass"] * g[k] * t) < 1e-14
    # the work of the force is the kinetic energy gained; the power heats the gas
    kinetic = 0.5 * 1.3 * ((0.1 + g[0] * t) ** 2 + (g[1] * t) ** 2 - 0.01)
    assert abs(t1["external_work"] - kinetic - 0.01 * 100 * t) < 1e-13
    assert abs(t1["energy"] - t0["energy"] - t1["external_work"]) < 1e-14


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("dim", [2, 3])
def test_lagrange_constant_acceleration_and_element_forces(dim, backend):
    g = np.array([300.0, -200.0, 100.0])[:dim]
    v0 = np.array([0.1, 0.0, 0.0])[:dim]
    sim = lagrange_block(dim, backend, velocity=v0, n=4)
    x0 = sim.node_coords().copy()
    t0, t = sim.totals(), 0.0
    for _ in range(10):
        sim.add_external("nodes", "acceleration", g)
        t += sim.step()
    t1 = sim.totals()
    v = np.stack([sim.nodes.data["velocity"][a] for a in "xyz"[:dim]], axis=1)
    np.testing.assert_allclose(v, np.broadcast_to(v0 + g * t, v.shape),
                               atol=1e-10 * np.abs(g).max() * t)
    np.testing.assert_allclose(sim.node_coords(), x0 + v0 * t + 0.5 * g * t * t, atol=1e-14)
    for k, a in enumerate("xyz"[:dim]):
        assert abs(t1[f"momentum_{a}"] - t0[f"momentum_{a}"] - t1["mass"] * g[k] * t) < \
            1e-12 * t1["mass"] * np.abs(g).max() * t
    assert abs(t1["energy"] - t0["energy"] - t1["external_work"]) < 1e-12 * t1["external_work"]
    # an element force goes to its nodes in equal shares: the momentum gained is sum F t
    sim = lagrange_block(dim, backend, n=4)
    t0, t = sim.totals(), 0.0
    F = np.array([2.0, 1.0, -1.0])[:dim]
    for _ in range(5):
        sim.add_external("elements", "force", F)
        sim.add_external("elements", "power", np.full(len(sim.elements), 3.0))
        t += sim.step()
    t1 = sim.totals()
    for k, a in enumerate("xyz"[:dim]):
        expected = F[k] * len(sim.elements) * t
        assert abs(t1[f"momentum_{a}"] - t0[f"momentum_{a}"] - expected) < 1e-12 * abs(expected)
    assert abs(t1["internal"] - t0["internal"] - 3.0 * len(sim.elements) * t) < 1e-9 * 3.0 * t
    assert abs(t1["energy"] - t0["energy"] - t1["external_work"]) < 1e-12 * t1["external_work"]


def test_add_external_refuses_what_a_set_does_not_take():
    sim = lagrange_block(2, "c")
    with pytest.raises(InputError, match="'nodes' of Lagrange takes 'force', 'acceleration'"):
        sim.add_external("nodes", "power", 1.0)
    with pytest.raises(InputError, match="no element set 'cells'"):
        sim.add_external("cells", "force", [1.0, 0.0])
    with pytest.raises(InputError, match=r"expected 36 \(own\)"):
        sim.add_external("nodes", "force", np.ones((5, 2)))
    with pytest.raises(InputError, match="element 2 has the non-finite value"):
        sim.add_external("nodes", "force", np.where(np.arange(36)[:, None] == 2, np.nan, 1.0)
                         * np.ones((36, 2)))


# ---- advance driven by an outer clock ---------------------------------------------
def _three_methods():
    return [scenes.create("riemann", method="sph", n=200, switch="cullen_dehnen",
                          corrector=True),
            scenes.create("sedov", method="sph", n=12, t_end=0.01),
            scenes.create("riemann", method="fvm", n=100),
            scenes.create("taylor_bar", n=2)]


def test_advance_by_an_outer_clock_equals_step():
    """N calls of advance(dt) with the clock's own time equal N step(dt) bit for bit,
    dt from the method's own stable_dt (SPH's dt growth and Cullen & Dehnen switch read
    the last step, which advance keeps)."""
    stepped, clocked = _three_methods(), _three_methods()
    for a, b in zip(stepped, clocked):
        t, dts_a, dts_b = 0.0, [], []
        for _ in range(12):
            dt = a.stable_dt()
            dts_a.append(dt)
            a.step(dt)
            dt = b.stable_dt()
            dts_b.append(dt)
            b.advance(dt)
            b.check()
            t += dt
        assert dts_a == dts_b
        assert t == sum(dts_a)
        assert all(same(x.data, y.data) for x, y in zip(a.sets.values(), b.sets.values()))


# ---- elements_changed ---------------------------------------------------------------
def _sph_gas(records=None):
    sim = scenes.create("riemann", method="sph", n=120, t_end=0.05)
    if records is not None:  # a fresh simulation on these records
        p = Storage(sim.particles.dtype, data=records)
        sim = SPH(p, eos=sim.eos, params=sim.params, boundaries=sim.boundaries,
                  t_end=0.05, corrector=sim.corrector, skin=sim.skin, cfl=sim.cfl)
    return sim


@pytest.mark.parametrize("rates", [True, False])
def test_sph_elements_changed(rates):
    sim = _sph_gas()
    for _ in range(5):
        sim.step()
    p = sim.particles
    x = p.data["coords"]["x"].copy()
    new = p.data[(x > 0.7) & (x < 0.72)].copy()
    p.remove((x > 0.3) & (x < 0.32))           # remove a few particles
    new["coords"]["x"] += 0.004                 # and add a few between others
    p.append(new)
    sim.elements_changed("particles", rates=rates)
    fresh = _sph_gas(p.data.copy())
    if not rates:  # without rates the records' own rates are taken as they are
        fresh.particles.data[...] = p.data
        fresh.elements_changed("particles", rates=False)
    dt = min(sim.stable_dt(), 1e-3)
    for _ in range(3):
        sim.step(dt)
        fresh.step(dt)
    assert same(sim.particles.data, fresh.particles.data)


def test_sph_positions_changed_is_elements_changed_without_rates():
    a, b = _sph_gas(), _sph_gas()
    for sim in (a, b):
        sim.particles.data["coords"]["x"] *= 1.0001
    a.positions_changed()
    b.elements_changed("particles", rates=False)
    for _ in range(3):
        a.step(1e-3)
        b.step(1e-3)
    assert same(a.particles.data, b.particles.data)


@pytest.mark.parametrize("backend", BACKENDS)
def test_euler_elements_changed(backend):
    """Cells removed and appended again (a new order, the ghost plan and the face list
    of other cells): the next steps equal a fresh simulation on the same records."""
    sim = scenes.create("riemann", method="fvm", n=60, backend=backend)
    for _ in range(5):
        sim.step()
    cells = sim.cells
    moved = cells.data[cells.data["coords"]["x"] > 0.8].copy()
    cells.remove(cells.data["coords"]["x"] > 0.8)
    cells.append(moved[::-1], keep_ids=True)
    sim.elements_changed("cells")
    fresh = Euler(Storage(cells.dtype, data=cells.data.copy()), materials=sim.eos[0],
                  lower=sim.lower, upper=sim.upper, boundary=sim.boundary, scheme=sim.scheme,
                  cfl=sim.cfl, backend=backend, init=False)
    dt = sim.stable_dt()
    assert dt == fresh.stable_dt()
    for _ in range(4):
        sim.step(dt)
        fresh.step(dt)
    assert same(sim.cells.data, fresh.cells.data)


@pytest.mark.parametrize("backend", BACKENDS)
def test_lagrange_elements_changed(backend):
    """Elements removed (a hole) and re-appended (new ids, last): with rates=True the
    next steps equal a fresh simulation on the same records (its maps, masses and nodal
    forces from them)."""
    def block(cells=None, points=None):
        mesh = meshes.rectangle(1.0, 1.0, 6, 6)
        if cells is not None:
            mesh = meshes.Mesh(points, cells)
        return Lagrange(mesh, mode="plane_strain", density=1000.0,
                        eos=LinearElastic(1e9, 1000.0), strength=Elastic(1e8),
                        velocity=(30.0, -10.0), backend=backend, locking="none")

    sim = block()
    for _ in range(3):
        sim.step()
    el = sim.elements
    gone = np.isin(el.data["id"], [3, 4])
    back = np.isin(el.data["id"], [10, 11, 12])
    again = el.data[back].copy()
    el.remove(gone | back)
    el.append(again)  # new, larger ids: the records stay in id order
    sim.elements_changed("elements")
    fresh = block(el.data["vertices"].copy(), sim.node_coords().copy())
    for name in ("nodes", "elements"):
        mine, theirs = sim.sets[name].data, fresh.sets[name].data
        for field in mine.dtype.names:
            if field != "id":
                theirs[field] = mine[field]
    fresh.refresh_forces()
    dt = sim.cfl * 1e-7
    for _ in range(4):
        sim.step(dt)
        fresh.step(dt)
    for name in ("nodes", "elements"):
        mine, theirs = sim.sets[name].data, fresh.sets[name].data
        assert all(same(mine[f], theirs[f]) for f in mine.dtype.names if f != "id")


def test_elements_changed_names_the_set_and_drops_its_pending_sources():
    sim = lattice_sph(6, 1)
    with pytest.raises(InputError, match="no element set 'cells'"):
        sim.elements_changed("cells")
    sim.add_external("particles", "force", [1.0])
    sim.elements_changed("particles")
    assert sim.take_external() == {}
