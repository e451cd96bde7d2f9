"""Per-rank CPU time per step of the SPH ``sedov`` run, split by phase: what the halo
costs each rank against the serial step, measurable on a busy machine.

    mpiexec -n 2 .venv/bin/python benchmarks/parallel_cpu.py [--skip 200] [--steps 40]
                                                          [--profile DIR] [--set k=v]
    .venv/bin/python benchmarks/parallel_cpu.py ...          (the serial reference)

The scene (default ``n=200 t_end=0.02``, as ``benchmarks/parallel.py``) runs ``--skip``
steps, then ``--steps`` measured ones.  Every clock of the run -- the method's
``timings`` (``kernels``: the C kernels, ``search``: neighbour-list builds), the
decomposition's ``clock`` (``wait``: reductions, ``exchange``: halo refreshes, plan
builds, migration) -- reads ``time.process_time`` instead of the wall clock, so that a
rank that loses its core to another job is not charged for it (MPICH polls while it
waits: waiting still counts).  Printed per rank: ms of CPU per step in total and per
clock, list rebuilds per step, bytes sent, own and alien counts.  The busiest rank's CPU
against the serial run's is the CPU speed-up; ``--profile DIR`` writes each rank's
cProfile (same timer) as ``DIR/rank-R.txt``.
"""

import argparse
import cProfile
import io
import pstats
import sys
import time
from pathlib import Path

time.perf_counter = time.process_time  # every clock of the run: CPU time (see above)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from parallel import _scene  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip", type=int, default=200)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--set", action="append", default=None)
    ap.add_argument("--opt", action="append", default=[], help="decomposition k=v")
    ap.add_argument("--profile")
    args = ap.parse_args(argv)
    from mpi4py import MPI

    from pyphia_lite import tasks
    from pyphia_lite.cli import parse_sets

    comm = MPI.COMM_WORLD
    rank, size = comm.Get_rank(), comm.Get_size()
    tasks.set_threads(1)
    sim = _scene("sedov", args.set or ["n=200", "t_end=0.02"])
    if size > 1:
        from pyphia_lite.parallel import PARALLEL_KEYS, decompose

        decompose(sim, comm, **parse_sets(args.opt, PARALLEL_KEYS))
    for _ in range(args.skip):
        sim.step()

    def snap():
        c = sim.decomposition.clock if sim.decomposition is not None else None
        return (time.process_time(), dict(sim.timings),
                (c.wait, c.exchange, c.sent) if c else (0.0, 0.0, 0))

    comm.Barrier()
    a = snap()
    prof = cProfile.Profile(time.process_time) if args.profile else None
    if prof:
        prof.enable()
    for _ in range(args.steps):
        sim.step()
    if prof:
        prof.disable()
    b = snap()
    n = args.steps
    per = {k: (b[1][k] - a[1].get(k, 0)) / n for k in b[1]}
    p = sim.sets["particles"]
    line = (f"rank {rank}/{size}: cpu {(b[0] - a[0]) / n * 1e3:.1f} ms/step | kernels "
            f"{per['kernels'] * 1e3:.1f} search {per['search'] * 1e3:.1f} exchange "
            f"{(b[2][1] - a[2][1]) / n * 1e3:.1f} wait {(b[2][0] - a[2][0]) / n * 1e3:.1f}"
            f" | list rebuilds {per['rebuilds']:.2f}/step, sent "
            f"{(b[2][2] - a[2][2]) / n / 1e3:.0f} kB/step, own {p.n_own}, aliens {p.n_alien}")
    lines = comm.gather(line)
    if rank == 0:
        print(f"steps {args.skip}..{args.skip + n}:", *lines, sep="\n", flush=True)
    if prof:
        out = io.StringIO()
        pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(40)
        Path(args.profile).mkdir(parents=True, exist_ok=True)
        (Path(args.profile) / f"rank-{rank}.txt").write_text(out.getvalue())


if __name__ == "__main__":
    main()
