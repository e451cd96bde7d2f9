"""The common fields of every element, as ``(name, dtype)`` pairs.

Fields are chosen at run time: a scene's dtype is the union of what its methods,
equations of state and strength models declare (docs/design.md, section 1, "model no
more than a scene needs").  The building blocks:

* vectors are compounds of ``x`` / ``x, y`` / ``x, y, z`` (:func:`vector`),
* scalars are compounds of one ``value`` (:func:`scalar`),
* symmetric tensors are compounds of their independent components
  (:func:`sym_tensor`: ``xx``; ``xx, yy, xy`` (+ ``zz`` out of plane); ``xx, yy, zz,
  xy, xz, yz``),
* integers (``id``, ``kind``, ``material``, ``rank``) are plain integer fields.

The module-level names (``coords``, ``velocity``, ``size`` ...) are the 3D forms,
so that::

    from pyphia_lite.data.types import *
    np.dtype([coords, velocity, size])

builds the dtype of the example of docs/design.md, section 1.  The element kinds of
the element table (:class:`ElementKind`) and the fields each kind may carry
(:func:`element_fields`) are here too; a method still declares only what it reads.
"""

from enum import IntEnum

import numpy as np

AXES = ("x", "y", "z")
F8 = np.dtype(np.float64)


def vector_dtype(dim=3):
    """Compound dtype of ``dim`` doubles named ``x``, ``y``, ``z``."""
    if dim not in (1, 2, 3):
        raise ValueError(f"dim must be 1, 2 or 3, got {dim!r}")
    return np.dtype([(a, F8) for a in AXES[:dim]])


SCALAR_DTYPE = np.dtype([("value", F8)])


def sym_tensor_components(dim=3, out_of_plane=False):
    """Names of the independent components of a symmetric tensor.

    1D: ``xx`` (+ ``yy, zz`` with ``out_of_plane``); 2D: ``xx, yy, xy`` (+ ``zz``
    with ``out_of_plane``, for plane strain and axisymmetry); 3D: ``xx, yy, zz, xy,
    xz, yz``.
    """
    if dim == 1:
        return ("xx", "yy", "zz") if out_of_plane else ("xx",)
    if dim == 2:
        return ("xx", "yy", "xy", "zz") if out_of_plane else ("xx", "yy", "xy")
    if dim == 3:
        return ("xx", "yy", "zz", "xy", "xz", "yz")
    raise ValueError(f"dim must be 1, 2 or 3, got {dim!r}")


def vector(name, dim=3):
    """A vector field ``(name, {x[, y[, z]]: f8})``."""
    return (name, vector_dtype(dim))


def scalar(name):
    """A scalar field ``(name, {value: f8})``."""
    return (name, SCALAR_DTYPE)


def sym_tensor(name, dim=3, out_of_plane=False):
    """A symmetric-tensor field: a compound of its components (see
    :func:`sym_tensor_components`)."""
    return (name, np.dtype([(c, F8) for c in sym_tensor_components(dim, out_of_plane)]))


def integer(name, dtype=np.int64):
    """A plain integer field."""
    return (name, np.dtype(dtype))


def vertices(dim=3):
    """Vertex indices of a simplex cell: ``dim + 1`` int64 node indices."""
    return ("vertices", np.dtype((np.int64, (dim + 1,))))


# --- the common fields (3D forms) ------------------------------------------------
coords = vector("coords")
velocity = vector("velocity")
force = vector("force")
acceleration = vector("acceleration")
horizon = scalar("horizon")
size = scalar("size")
density = scalar("density")
energy = scalar("energy")
energy_rate = scalar("energy_rate")
sound_speed = scalar("sound_speed")
pressure = scalar("pressure")
mass = scalar("mass")
volume = scalar("volume")
strain_rate = sym_tensor("strain_rate")
stress = sym_tensor("stress")
id = integer("id")  # noqa: A001 - the field is called id
kind = integer("kind", np.int32)
material = integer("material", np.int32)
rank = integer("rank", np.int32)


class ElementKind(IntEnum):
    """The kinds of element that share one storage (the element table, docs/design.md section 1)."""

    FIXED_CELL = 0
    MOVING_CELL = 1
    SPH_PARTICLE = 2
    MD_ATOM = 3


_COMMON = ("coords", "horizon", "size", "kind", "material", "velocity")
_KIND_FIELDS = {
    ElementKind.FIXED_CELL: _COMMON + ("density", "energy", "energy_rate", "sound_speed"),
    ElementKind.MOVING_CELL: _COMMON
    + ("density", "energy", "energy_rate", "sound_speed", "mass", "strain_rate", "vertices"),
    ElementKind.SPH_PARTICLE: _COMMON
    + ("density", "energy", "energy_rate", "sound_speed", "mass", "strain_rate"),
    ElementKind.MD_ATOM: _COMMON + ("force", "acceleration"),
}


def field(name, dim=3):
    """The common field called ``name`` in ``dim`` dimensions, as ``(name, dtype)``.

    Raises
    ------
    KeyError
        For a name that is not a common field; the message lists the known ones.
    """
    vectors = {"coords", "velocity", "force", "acceleration"}
    scalars = {"horizon", "size", "density", "energy", "energy_rate", "sound_speed",
               "pressure", "mass", "volume"}
    tensors = {"strain_rate", "stress"}
    ints = {"id": np.int64, "kind": np.int32, "material": np.int32, "rank": np.int32}
    if name in vectors:
        return vector(name, dim)
    if name in scalars:
        return scalar(name)
    if name in tensors:
        return sym_tensor(name, dim)
    if name in ints:
        return integer(name, ints[name])
    if name == "vertices":
        return vertices(dim)
    known = sorted(vectors | scalars | tensors | set(ints) | {"vertices"})
    raise KeyError(f"no common field {name!r}; known fields: {', '.join(known)}")


def element_fields(kind, dim=3):
    """All fields an element of ``kind`` may carry (the element table of docs/design.md, section 1).

    A method declares the subset it reads; this is the upper bound, used by
    documentation, tests and generic tools.
    """
    return [field(name, dim) for name in _KIND_FIELDS[ElementKind(kind)]]


def components(array, name):
    """``[(label, view), ...]`` of the field ``name`` of a structured array: one entry
    ``(name, values)`` for a scalar ``{value}`` compound or a plain field, else one
    ``("name.c", values)`` per component ``c`` (views, no copies)."""
    dt = array.dtype[name]
    if dt.names == ("value",):
        return [(name, array[name]["value"])]
    if dt.names:
        return [(f"{name}.{c}", array[name][c]) for c in dt.names]
    return [(name, array[name])]


def columns(array, name, dim=None):
    """The components of the field ``name`` as an ``(n, k)`` float64 array (a copy).

    Parameters
    ----------
    array : numpy.ndarray
        Structured records (a Storage's ``data``, a snapshot's set).
    name : str
        A compound field (``coords``: its ``x, y, z`` in order) or a plain field of any
        shape per record (flattened to ``k`` columns).
    dim : int, optional
        Only the first ``dim`` components of a compound field.

    Returns
    -------
    numpy.ndarray
        Shape ``(n, k)`` also for ``n = 0``, where ``np.stack`` of no rows would fail.
    """
    c = array[name]
    names = array.dtype[name].names
    if names:
        return np.stack([np.asarray(c[a], dtype=float) for a in names[:dim]], axis=1)
    return np.asarray(c, dtype=float).reshape(len(array), int(np.prod(c.shape[1:], dtype=int)))


def make_dtype(fields):
    """One structured dtype from a list of ``(name, dtype)`` pairs, duplicates merged.

    The same name twice with the same dtype is kept once; with different dtypes it
    is an error naming the field.  Records are aligned so C sees aligned doubles.
    """
    seen = {}
    for name, dt in fields:
        dt = np.dtype(dt)
        if name in seen and seen[name] != dt:
            raise ValueError(f"field {name!r} declared twice with different dtypes: "
                             f"{seen[name]} and {dt}")
        seen.setdefault(name, dt)
    return np.dtype(list(seen.items()), align=True)


__all__ = [
    "AXES", "SCALAR_DTYPE", "ElementKind", "vector_dtype", "sym_tensor_components",
    "vector", "scalar", "sym_tensor", "integer", "vertices", "field", "element_fields",
    "components", "columns", "make_dtype",
    "coords", "velocity", "force", "acceleration", "horizon", "size", "density", "energy",
    "energy_rate", "sound_speed", "pressure", "mass", "volume", "strain_rate", "stress",
    "id", "kind", "material", "rank",
]
