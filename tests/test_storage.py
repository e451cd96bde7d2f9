"""Storage: the verbatim promise, fields at run time, grow/shrink, aliens, HDF5, C bridge."""

import shutil
import subprocess

import h5py
import numpy as np
import pytest

from pyphia_lite.data import Storage
from pyphia_lite.data.cview import kernel_view
from pyphia_lite.data.kernels import axpy, kinetic_energy
from pyphia_lite.data.types import *
from pyphia_lite.errors import InputError

SNIPPET = '''
import numpy as np
from pyphia_lite.data.types import *
from pyphia_lite.data import Storage
storage = Storage(np.dtype([coords, velocity, size]), 10)
storage.data["coords"]["x"] = 5.0
storage.data["velocity"]["x"] = 5.0
storage.data["size"]["value"] = 5.0
'''


def test_verbatim_snippet():
    ns = {}
    exec(compile(SNIPPET, "<snippet>", "exec"), ns)
    s = ns["storage"]
    assert isinstance(s.data, np.ndarray)
    assert len(s) == 10
    assert np.all(s.data["coords"]["x"] == 5.0) and np.all(s.data["coords"]["y"] == 0.0)
    assert np.all(s.data["velocity"]["x"] == 5.0)
    assert np.all(s.data["size"]["value"] == 5.0)
    assert s.data.dtype.names == ("coords", "velocity", "size")
    assert s.dim == 3


def _snippet_storage():
    return Storage(np.dtype([coords, velocity, size]), 10)


def test_hdf5_layout_exact(tmp_path):
    s = _snippet_storage()
    path = tmp_path / "s.h5"
    s.to_hdf5(path)
    with h5py.File(path, "r") as f:
        ds = f["storage"]
        assert list(f) == ["storage"]
        assert ds.shape == (10,) and ds.maxshape == (10,)
        tid = ds.id.get_type()
        assert tid.get_class() == h5py.h5t.COMPOUND
        assert [tid.get_member_name(i).decode() for i in range(tid.get_nmembers())] == [
            "coords", "velocity", "size"]
        for i, members in enumerate([("x", "y", "z"), ("x", "y", "z"), ("value",)]):
            sub = tid.get_member_type(i)
            assert sub.get_class() == h5py.h5t.COMPOUND
            assert tuple(sub.get_member_name(k).decode()
                         for k in range(sub.get_nmembers())) == members
            for k in range(sub.get_nmembers()):
                leaf = sub.get_member_type(k)
                assert leaf.get_class() == h5py.h5t.FLOAT and leaf.get_size() == 8
                assert leaf.get_order() == h5py.h5t.ORDER_LE
    if shutil.which("h5dump"):
        text = subprocess.run(["h5dump", "-H", str(path)], capture_output=True, text=True).stdout
        flat = " ".join(text.split())
        expected = ('DATASET "storage" { DATATYPE H5T_COMPOUND { H5T_COMPOUND { '
                    'H5T_IEEE_F64LE "x"; H5T_IEEE_F64LE "y"; H5T_IEEE_F64LE "z"; } "coords"; '
                    'H5T_COMPOUND { H5T_IEEE_F64LE "x"; H5T_IEEE_F64LE "y"; H5T_IEEE_F64LE "z"; '
                    '} "velocity"; H5T_COMPOUND { H5T_IEEE_F64LE "value"; } "size"; } '
                    'DATASPACE SIMPLE { ( 10 ) / ( 10 ) }')
        assert expected in flat


def test_hdf5_roundtrip_and_require(tmp_path):
    s = Storage(np.dtype([coords, velocity, size]), 7)
    s.data["coords"]["y"] = np.arange(7.0)
    path = tmp_path / "r.h5"
    s.to_hdf5(path, name="particles")
    back = Storage.from_hdf5(path, name="particles", require=[coords, size])
    assert back.dtype == s.dtype
    np.testing.assert_array_equal(back.data, s.data)
    with pytest.raises(InputError, match="'density' is missing"):
        Storage.from_hdf5(path, name="particles", require=[density])
    with pytest.raises(InputError, match="'coords' has dtype"):
        Storage.from_hdf5(path, name="particles", require=[vector("coords", 2)])
    with pytest.raises(InputError, match="no dataset 'nope'"):
        Storage.from_hdf5(path, name="nope")


def test_vectors_per_dimension_and_tensors():
    assert vector("coords", 1)[1].names == ("x",)
    assert vector("coords", 2)[1].names == ("x", "y")
    assert scalar("density")[1].names == ("value",)
    assert sym_tensor("stress", 2)[1].names == ("xx", "yy", "xy")
    assert sym_tensor("stress", 2, out_of_plane=True)[1].names == ("xx", "yy", "xy", "zz")
    assert sym_tensor("stress", 3)[1].names == ("xx", "yy", "zz", "xy", "xz", "yz")
    s = Storage(make_dtype([vector("coords", 2), sym_tensor("stress", 2)]), 3)
    assert s.dim == 2


def test_columns_are_the_components_in_order_also_for_no_rows():
    a = np.zeros(3, make_dtype([vector("coords", 3), integer("id"), ("m", (np.float32, (2, 2)))]))
    a["coords"]["x"], a["coords"]["y"], a["coords"]["z"] = [1, 2, 3], [4, 5, 6], [7, 8, 9]
    a["m"] = np.arange(12).reshape(3, 2, 2)
    c = columns(a, "coords")
    assert c.dtype == np.float64 and c.tolist() == [[1, 4, 7], [2, 5, 8], [3, 6, 9]]
    assert columns(a, "coords", dim=2).tolist() == [[1, 4], [2, 5], [3, 6]]
    assert columns(a, "m").tolist() == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]]
    assert columns(a, "id").shape == (3, 1)
    assert columns(a[:0], "coords").shape == (0, 3)
    c[0, 0] = -1.0
    assert a["coords"]["x"][0] == 1.0  # a copy


def test_element_kinds_follow_the_design_table():
    names = {k: [f[0] for f in element_fields(k)] for k in ElementKind}
    for k in ElementKind:
        for common in ("coords", "horizon", "size", "kind", "material", "velocity"):
            assert common in names[k]
    assert "vertices" in names[ElementKind.MOVING_CELL]
    assert "vertices" not in names[ElementKind.SPH_PARTICLE]
    assert "mass" in names[ElementKind.SPH_PARTICLE] and "mass" not in names[
        ElementKind.FIXED_CELL]
    assert "force" in names[ElementKind.MD_ATOM] and "density" not in names[ElementKind.MD_ATOM]
    Storage(make_dtype(element_fields(ElementKind.MOVING_CELL, dim=2)), 4)
    with pytest.raises(KeyError, match="known fields"):
        field("nonsense")


def test_add_drop_require_keep_values():
    s = Storage(np.dtype([coords, velocity]), 5)
    s.data["velocity"]["z"] = np.arange(5.0)
    s.add_field(density, fill=2.0)
    assert np.all(s.data["density"]["value"] == 2.0)
    np.testing.assert_array_equal(s.data["velocity"]["z"], np.arange(5.0))
    added = s.require([density, mass, id])
    assert added == ["mass", "id"]
    np.testing.assert_array_equal(s.data["id"], np.arange(5))
    assert s.require([density, mass]) == []
    s.drop_field("mass")
    assert "mass" not in s.fields
    np.testing.assert_array_equal(s.data["velocity"]["z"], np.arange(5.0))
    with pytest.raises(InputError, match="exists already"):
        s.add_field(density)
    with pytest.raises(InputError, match="no field 'mass'"):
        s.drop_field("mass")
    with pytest.raises(InputError, match="'density' has dtype"):
        s.require([("density", np.float32)])


def test_grow_shrink_reorder_keep_unique_ids():
    s = Storage(np.dtype([id, coords]), 4)
    s.data["coords"]["x"] = np.arange(4.0)
    sl = s.append(n=3)
    assert sl == slice(4, 7)
    np.testing.assert_array_equal(s.data["id"], np.arange(7))
    removed = s.remove(s.data["id"] % 2 == 1)
    np.testing.assert_array_equal(removed["id"], [1, 3, 5])
    np.testing.assert_array_equal(s.data["id"], [0, 2, 4, 6])
    s.append(n=2)  # fresh ids never reuse removed ones
    assert list(s.data["id"]) == [0, 2, 4, 6, 7, 8]
    s.reorder(np.array([5, 4, 3, 2, 1, 0]))
    assert list(s.data["id"]) == [8, 7, 6, 4, 2, 0]
    assert s.data["coords"]["x"][-1] == 0.0
    s.append(removed, keep_ids=True)  # migration back
    assert sorted(s.data["id"]) == [0, 1, 2, 3, 4, 5, 6, 7, 8]
    with pytest.raises(InputError, match="'id' would not stay unique"):
        s.append(removed, keep_ids=True)
    big = s.append(n=1000)
    assert len(s) == 1009 and len(np.unique(s.data["id"])) == 1009 and big.stop == 1009
    with pytest.raises(InputError, match="bool array of shape"):
        s.remove(np.zeros(3, bool))
    with pytest.raises(InputError, match="every index exactly once"):
        s.reorder(np.zeros(len(s), dtype=int))
    with pytest.raises(InputError, match="integer array of shape"):
        s.reorder(np.zeros(2, dtype=int))


def test_aliens_follow_own_without_copying():
    s = Storage(np.dtype([id, coords, mass]), 3)
    s.data["mass"]["value"] = 1.0
    ghosts = np.zeros(2, dtype=s.dtype)
    ghosts["id"] = [100, 101]
    ghosts["mass"]["value"] = 5.0
    s.aliens.set(ghosts)
    both = s.with_aliens
    assert len(both) == 5 and len(s) == 3 and len(s.aliens) == 2
    assert np.shares_memory(both, s.data)  # own data is not copied
    np.testing.assert_array_equal(both["id"], [0, 1, 2, 100, 101])
    both["mass"]["value"][0] = 7.0
    assert s.data["mass"]["value"][0] == 7.0
    s.append(n=2)  # own grows: aliens stay after the own elements
    np.testing.assert_array_equal(s.with_aliens["id"], [0, 1, 2, 3, 4, 100, 101])
    s.remove(s.data["id"] == 1)
    np.testing.assert_array_equal(s.with_aliens["id"], [0, 2, 3, 4, 100, 101])
    s.aliens.append(ghosts[:1])
    assert len(s.aliens) == 3
    s.aliens.clear()
    assert len(s.with_aliens) == len(s) == 4
    with pytest.raises(InputError, match="aliens: records have dtype"):
        s.aliens.set(np.zeros(1, dtype=np.dtype([coords])))


def test_bad_input_names_the_problem():
    with pytest.raises(InputError, match="structured dtype"):
        Storage(np.float64, 3)
    with pytest.raises(InputError, match="n must be >= 0"):
        Storage(np.dtype([coords]), -1)
    s = Storage(np.dtype([coords, velocity]), 4)
    with pytest.raises(InputError, match="missing fields"):
        s.append(np.zeros(2, dtype=np.dtype([coords])))
    with pytest.raises(InputError, match="kernel needs field 'mass'"):
        kernel_view(s.data, {"mass": "scalar"})
    with pytest.raises(InputError, match="field 'coords' has dtype .* expects a scalar"):
        kernel_view(s.data, {"coords": "scalar"})
    with pytest.raises(InputError, match="C-contiguous"):
        kernel_view(s.data[::2], {"coords": "vector"})
    with pytest.raises(InputError, match="unknown field shape"):
        kernel_view(s.data, {"coords": "matrix"})
    with pytest.raises(InputError, match="1-D array of records"):
        kernel_view(s.data.reshape(2, 2), {"coords": "vector"})
    with pytest.raises(InputError, match="same dtype"):
        s.require([mass])
        axpy(s, "coords", "mass", 1.0)


def test_kernel_view_offsets_are_the_dtype_offsets():
    s = Storage(make_dtype([id, coords, mass, velocity]), 3)
    v = kernel_view(s.data, {"mass": "scalar", "velocity": "vector", "id": "i8"})
    assert v.stride == s.dtype.itemsize
    for name in ("mass", "velocity", "id"):
        assert v.off[name] == s.dtype.fields[name][1]
    assert v.dim == 3 and v.n == 3


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_c_kernels_equal_numpy_twins(dim):
    rng = np.random.default_rng(dim)
    s = Storage(make_dtype([id, vector("coords", dim), scalar("mass"),
                            vector("velocity", dim)]), 50_001)
    for a in s.dtype["velocity"].names:
        s.data["velocity"][a] = rng.normal(size=len(s))
        s.data["coords"][a] = rng.random(len(s))
    s.data["mass"]["value"] = rng.random(len(s))
    e_c = kinetic_energy(s)
    e_np = kinetic_energy(s, backend="numpy")
    assert abs(e_c - e_np) <= 1e-12 * abs(e_np)
    twin = s.data.copy()
    axpy(s, "coords", "velocity", 0.25)
    from pyphia_lite.data.kernels import axpy_numpy

    axpy_numpy(twin, "coords", "velocity", 0.25)
    np.testing.assert_array_equal(s.data, twin)  # elementwise: bit-identical


def test_kinetic_energy_independent_of_threads():
    from pyphia_lite.tasks import TaskManager

    rng = np.random.default_rng(1)
    s = Storage(make_dtype([scalar("mass"), vector("velocity", 3)]), 100_003)
    s.data["mass"]["value"] = rng.random(len(s))
    s.data["velocity"]["x"] = rng.normal(size=len(s))
    results = {kinetic_energy(s, manager=TaskManager(t)) for t in (1, 2, 3, 4)}
    assert len(results) == 1  # bit-identical


def test_empty_storage_kernels():
    s = Storage(make_dtype([scalar("mass"), vector("velocity", 2)]), 0)
    assert kinetic_energy(s) == 0.0
    axpy(s, "velocity", "velocity", 1.0)
