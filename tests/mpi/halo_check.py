"""The halo a rank receives against the pairs its elements need, after some steps.

    mpiexec -n K python halo_check.py SCENE OUT.npz --steps N [--set ...] [--opt ...]
            [--hot ID --factor F]

``--hot ID --factor F`` multiplies the horizon of element ID by F after the scene is
built (a hot element with a large reach).  ``--migrate``: after the steps, one
migration (generators following their elements, no load shift); saved are the
elements it moved and whether the plan was kept (its version unchanged).  After N
steps every rank refreshes its aliens once more; rank 0 saves, per rank, the own ids,
coordinates and horizons and the ids of the aliens that came from other ranks (the
halo; boundary ghosts excluded), the halo plans' margins and the bytes a refresh sends.
"""

import argparse
import sys

import numpy as np
from mpi4py import MPI

from pyphia_lite import scenes
from pyphia_lite.cli import parse_sets
from pyphia_lite.parallel import PARALLEL_KEYS, decompose
from pyphia_lite.parallel.comm import abort_on_error
from pyphia_lite.parallel.exchange import coords_of, horizon_of


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("scene")
    ap.add_argument("out")
    ap.add_argument("--steps", type=int, default=0)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--opt", action="append", default=[])
    ap.add_argument("--hot", type=int, default=-1)
    ap.add_argument("--factor", type=float, default=1.0)
    ap.add_argument("--migrate", action="store_true")
    args = ap.parse_args()
    comm = MPI.COMM_WORLD
    sim = scenes.create(args.scene, **parse_sets(args.set, scenes.defaults(args.scene)))
    name = next(iter(sim.sets))
    if args.hot >= 0:
        d = sim.sets[name].data
        d["horizon"]["value"][d["id"] == args.hot] *= args.factor
    decompose(sim, comm, **parse_sets(args.opt, PARALLEL_KEYS))
    for _ in range(args.steps):
        sim.step()
    version, moved = sim.halo.version(name), 0
    if args.migrate:
        moved = sim.decomposition._migrate(sim, False)
    kept = sim.halo.version(name) == version and name in sim.halo.plans
    sent0 = sim.decomposition.clock.sent
    sim.refresh_aliens(name)
    storage = sim.sets[name]
    plan = sim.halo.plans[name]
    own = storage.data
    halo = storage.with_aliens[storage.n_own : storage.n_own + plan.n_recv]
    mine = {"ids": own["id"].copy(), "x": coords_of(own), "R": horizon_of(own),
            "halo": np.sort(halo["id"]), "margin": plan.margin,
            "sent": sim.decomposition.clock.sent - sent0, "moved": moved, "kept": kept}
    everyone = comm.gather(mine, root=0)
    if comm.Get_rank() == 0:
        out = {}
        for r, m in enumerate(everyone):
            for k, v in m.items():
                out[f"{k}_{r}"] = v
        np.savez(args.out, ranks=comm.Get_size(), **out)
    return 0


if __name__ == "__main__":
    with abort_on_error(MPI.COMM_WORLD):
        code = main()
    sys.exit(code)
