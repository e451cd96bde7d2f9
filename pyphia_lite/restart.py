"""Restart a run from the last complete snapshot of its HDF5 file, on any number of ranks.

``resume(path, overrides)`` rebuilds the scene recorded in the file (its name and
resolved parameters, updated by ``overrides``), lets it see the snapshot first
(``sim.prepare_restore(snapshot)`` where a simulation has one: a run that changed
method switches to the method the snapshot holds), replaces the element sets by the
snapshot's records (an extra ``rank`` field of a parallel run is dropped),
sets the time, the step count and the output schedule (``output_origin``), and
hands the snapshot's attributes to ``sim.restore_attrs`` (a method's own state, such
as the Lagrange method's next stable step), so that the restarted run takes the
same steps as the run that went on.  The ``vertices`` of a mesh
(``sim.output_meshes()``) index the node set as written; they become node ids
again.  The parallel state saved with the snapshot (generators, weights, options) is
returned for a :class:`~pyphia_lite.parallel.decomposition.Decomposition`; it
is used when the number of ranks is the one that wrote it, otherwise new
generators are laid over the domain.  Works serially as well.  ``resume(path,
snapshot=k)`` rebuilds the k-th snapshot instead, and ``replay(path)`` yields the
simulation at each snapshot in turn (the frames of ``run --gif``).

Layering: a restart rebuilds a scene, so it sits above the scenes, beside the command
line (``pyphia_lite.parallel.restart`` re-exports it for old imports); it imports the
scenes only when :func:`resume` is called.
"""

import json

import numpy as np

from pyphia_lite.errors import InputError


def read_header(path):
    """``(scene, parameters)`` recorded in a run's file."""
    from pyphia_lite import io

    try:
        run = io.load(path)
    except (OSError, FileNotFoundError) as exc:
        raise InputError(f"--restart: cannot open {path}: {exc}") from None
    try:
        if not len(run):
            raise InputError(f"--restart: {path} holds no complete snapshot")
        return str(run.scene), dict(run.parameters)
    finally:
        run.close()


def _plain(value):
    return tuple(value) if isinstance(value, list) else value


def records_for(storage, records, name):
    """``records`` converted to ``storage``'s dtype (every field must be there)."""
    out = np.zeros(len(records), dtype=storage.dtype)
    for field in storage.fields:
        if field not in records.dtype.names:
            raise InputError(f"--restart: set {name!r} of the snapshot has no field "
                             f"{field!r} that the scene needs")
        if records.dtype[field] != storage.dtype[field]:
            raise InputError(f"--restart: field {name}.{field} has dtype "
                             f"{records.dtype[field]}, the scene expects "
                             f"{storage.dtype[field]}")
        out[field] = records[field]
    return out


def resume(path, overrides=None, snapshot=-1):
    """The simulation of ``path``'s last complete snapshot (``snapshot``: another one, by
    its index in the file) and its saved parallel state.

    Returns
    -------
    sim : Simulation
        Time, step count and element sets as in the snapshot.
    state : dict
        ``snapshots`` (the original number of output times, or None),
        ``generators``, ``generator_weights`` (arrays or None) and ``parallel``
        (dict of the options, empty for a serial file).
    """
    from pyphia_lite import io, scenes

    scene, params = read_header(path)
    params = {k: _plain(v) for k, v in params.items()}
    params.update(overrides or {})
    sim = scenes.create(scene, **params)
    run = io.load(path)
    try:
        snap = run[snapshot]
        prepare = getattr(sim, "prepare_restore", None)
        if prepare is not None:  # e.g. a run that changed method (coupling.switch)
            prepare(snap)
        missing = [n for n in sim.sets if n not in snap.sets]
        if missing:
            raise InputError(f"--restart: the snapshot at step {snap.step} has no set "
                             f"{missing}; it holds {snap.sets}")
        records = {name: records_for(storage, snap[name], name)
                   for name, storage in sim.sets.items()}
        for cells, (nodes, _) in sim.output_meshes().items():
            if cells in records and nodes in records and \
                    "vertices" in records[cells].dtype.names:
                ids = records[nodes]["id"]
                verts = records[cells]["vertices"]
                if verts.size and (verts.min() < 0 or verts.max() >= len(ids)):
                    raise InputError(f"--restart: set {cells!r} refers to nodes beyond the "
                                     f"{len(ids)} of set {nodes!r}")
                records[cells]["vertices"] = ids[verts]
        for name, storage in sim.sets.items():
            storage.aliens.clear()
            if len(storage):
                storage.remove(np.ones(len(storage), dtype=bool))
            storage.append(records[name], keep_ids=True)
            # the records carry their rates: the method rebuilds only its lists and maps
            sim.elements_changed(name, rates=False)
        attrs = snap.attrs
        sim.time = snap.time
        sim.step_count = snap.step
        if "output_origin" in attrs:
            sim.output_origin = float(attrs["output_origin"])
        sim.restore_attrs(attrs)
        state = {
            "snapshots": int(attrs["output_snapshots"]) if "output_snapshots" in attrs
            else None,
            "generators": np.asarray(attrs["generators"]) if "generators" in attrs else None,
            "generator_weights": np.asarray(attrs["generator_weights"])
            if "generator_weights" in attrs else None,
            "parallel": json.loads(attrs["parallel"]) if "parallel" in attrs else {},
        }
    finally:
        run.close()
    return sim, state


def replay(path, overrides=None):
    """Every complete snapshot of ``path`` in turn, as the simulation :func:`resume`
    rebuilds at it: what the pictures of a run's output times are drawn from (``run
    --gif``: ``plot.save_animation(sim.picture() for sim in replay(path))``).  One
    simulation is alive at a time; serial."""
    from pyphia_lite import io

    with io.load(path) as run:
        count = len(run)
    for k in range(count):
        yield resume(path, overrides, snapshot=k)[0]

