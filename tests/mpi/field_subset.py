"""Rank 0 refreshes aliens from rank 1 by a kept :class:`HaloPlan` with a field subset
(:func:`~pyphia_lite.parallel.exchange.transfer`, the few-runs type of
``field_datatype``): the named fields arrive equal to the sender's records, every other
field of the aliens keeps what the first, full transfer put there.  A record with 4-byte
fields (unit 4) and one of 8-byte fields only (unit 8).  Exit status 0 when equal."""

import numpy as np
from mpi4py import MPI

from pyphia_lite.data import Storage
from pyphia_lite.data.types import integer, make_dtype, scalar, vector
from pyphia_lite.parallel.exchange import HaloPlan, transfer


def build(dtype, rank, seed):
    s = Storage(dtype, 29)
    rng = np.random.default_rng(seed + rank)
    s.data["id"] = np.arange(29) + 100 * rank
    for name in dtype.names:
        if name == "id":
            continue
        sub = s.data[name]
        for c in (dtype[name].names or ()):
            sub[c] = rng.normal(size=29) if sub[c].dtype.kind == "f" else \
                rng.integers(0, 1000, 29)
    return s


def check(dtype, fields, seed):
    comm = MPI.COMM_WORLD
    rank = comm.Get_rank()
    s = build(dtype, rank, seed)
    index = np.array([0, 3, 4, 5, 11, 28])
    counts = np.zeros(2, np.int64)
    counts[1 - rank] = len(index)
    plan = HaloPlan({1 - rank: index}, counts, 1)
    transfer(comm, [(s, plan, None)])  # the full records first
    theirs = build(dtype, 1 - rank, seed).data[index]
    assert np.array_equal(s.with_aliens[29:], theirs), "full transfer"
    first = s.with_aliens[29:].copy()
    # the partner changes every field; only ``fields`` travel the second time
    mine = s.data
    for name in dtype.names:
        for c in (dtype[name].names or ()):
            mine[name][c] = mine[name][c] * 3 + 1
    changed = build(dtype, 1 - rank, seed).data
    for name in dtype.names:
        for c in (dtype[name].names or ()):
            changed[name][c] = changed[name][c] * 3 + 1
    s.aliens.clear()
    transfer(comm, [(s, plan, fields)])
    got = s.with_aliens[29:]
    for name in dtype.names:
        want = changed[index][name] if name in fields else first[name]
        assert np.array_equal(got[name], want), f"field {name} ({dtype}, {fields})"


def main():
    assert MPI.COMM_WORLD.Get_size() == 2, "run with mpiexec -n 2"
    wide = make_dtype([integer("id"), vector("coords", 2), scalar("mass"),
                       scalar("density"), vector("velocity", 2), scalar("energy")])
    check(wide, ["coords", "density", "velocity"], 1)
    narrow = np.dtype([("id", "i8"), ("coords", [("x", "f4"), ("y", "f4")]),
                       ("kind", [("value", "i4")]), ("h", [("value", "f4")])])
    check(narrow, ["coords", "h"], 2)
    if MPI.COMM_WORLD.Get_rank() == 0:
        print("field_subset: ok", flush=True)


if __name__ == "__main__":
    main()
