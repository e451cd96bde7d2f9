"""Command line: ``python -m pyphia_lite info | list [SCENE ...] | run SCENE [--set k=v ...]
| convert RUN.h5 --to particles|cells [--set key=value ...] --out NEW.h5``.

``list`` gives one line per scene; ``list SCENE`` (and ``run SCENE --help``) every
parameter of every method of the scene -- name, default, unit, meaning -- and the
rough cost of its default run.

``run`` options: ``--set key=value`` (repeatable; values are parsed by the type
of the parameter's default: int, float, bool as 0/1/true/false, a tuple as
comma-separated numbers, else a string), ``--out FILE.h5`` (default
``SCENE.h5``; its folder is created), ``--plot FILE.png`` (its folder is created
and its format checked before the run starts), ``--gif FILE.gif`` (an animation, one
frame per snapshot, each drawn as ``--plot`` draws the end: ``restart.replay`` and
``plot.save_animation``; serial runs), ``--threads N`` (per rank under MPI;
default there: the node's cores shared by its ranks), ``--snapshots K``,
``--quiet``, ``--restart FILE.h5`` (resume from the file's last snapshot; the
scene may be omitted; without ``--out`` the restarted run appends its snapshots
to FILE.h5 itself, and says so; ``--out NEW.h5`` writes them to a new file
instead, which then holds the snapshots from the restart on).  A tqdm progress
bar is shown on a terminal (rank 0 only), nothing otherwise.

Under ``mpiexec -n N`` (detected from the process manager's environment before
mpi4py is imported; N > 1) the same scenes run in parallel
(:mod:`pyphia_lite.parallel`): ``--set load=time|count``, ``balance=K`` (0:
static generators), ``balance_c=``, ``weighted=1``, ``generators=x0,y0,x1,...``,
``balance_threshold=``, ``halo_skin=`` steer the decomposition and ``output=parts|gather``
the file (a part file per rank joined by the main file, or rank 0 gathering
everything); accepted serially too, where they do nothing; rank 0 prints.

``convert`` takes the last snapshot of a run, converts its element set into the other
method (:func:`pyphia_lite.coupling.convert.convert_simulation`: cells to SPH
particles, or particles to Euler cells; ``--set per_cell=K`` (particles per cell side),
``limiter=``, ``variant=``) and writes a file of one snapshot whose scene,
``converted``, rebuilds that method: ``run --restart NEW.h5`` goes on from it to the
run's end time (``--set t_end=`` changes it), on the original output schedule.  The
conversion's report (totals before and after) is printed and saved as the snapshot's
``conversion`` attribute.

Unknown scenes, keys or bad values end with a message that names the method
the key was checked against, the nearest keys ("did you mean"), the method a
key belongs to (``scheme``: ``--set method=fvm``), and lists what is accepted,
the scene's keys apart from the parallel ones, and exit status 2; a diverging
run prints the divergence (step, time, element, field, what to try) and where
the output so far is, and exits with status 3.
"""

import argparse
import os
import platform
import sys

from pyphia_lite.errors import DivergenceError, InputError


def parse_value(text, default):
    """Parse ``text`` by the type of ``default``."""
    if isinstance(default, bool):
        low = text.strip().lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise InputError(f"expected a boolean (0/1/true/false), got {text!r}")
    if isinstance(default, int):
        try:
            return int(text)
        except ValueError:
            pass
        try:
            f = float(text)
        except ValueError:
            f = None
        if f is not None and f.is_integer():
            return int(f)
        raise InputError(f"expected an integer, got {text!r}")
    if isinstance(default, float):
        try:
            return float(_fraction(text))
        except ValueError:
            raise InputError(f"expected a number, got {text!r}") from None
    if isinstance(default, (tuple, list)):
        try:
            return tuple(float(_fraction(v)) for v in text.split(","))
        except ValueError:
            raise InputError(f"expected comma-separated numbers, got {text!r}") from None
    if default is None:
        for conv in (int, float):
            try:
                return conv(text)
            except ValueError:
                pass
    return text


def _fraction(text):
    text = text.strip()
    if "/" in text:
        num, den = text.split("/", 1)
        return float(num) / float(den)
    return float(text)


def parse_sets(pairs, defaults, *, scene=None, method=None, extra=()):
    """``["key=value", ...]`` -> parameters, checked against ``defaults`` (with
    ``scene``, an unknown key gets the registry's message: the nearest keys, the
    method it belongs to, the parallel keys ``extra`` apart;
    :func:`pyphia_lite.scenes.unknown_keys`)."""
    params = {}
    split = []
    for pair in pairs or []:
        if "=" not in pair:
            raise InputError(f"--set expects key=value, got {pair!r}")
        key, text = pair.split("=", 1)
        split.append((key.strip(), text))
    unknown = [k for k, _ in split if k not in defaults]
    if unknown and scene is not None:
        from pyphia_lite import scenes

        raise InputError(scenes.unknown_keys(scene, method, unknown, cli=True, extra=extra))
    if unknown:
        raise InputError(f"unknown parameter {unknown[0]!r}; accepted: {', '.join(defaults)}")
    for key, text in split:
        try:
            params[key] = parse_value(text, defaults[key])
        except InputError as exc:
            raise InputError(f"parameter {key}: {exc}") from None
    return params


def source_revision():
    """`` (git 2c8c3dc, with local changes)`` when the package runs from a git checkout
    (an editable install), else ``""``: the release alone does not say which code ran."""
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return ""
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               timeout=10)
    except (OSError, subprocess.SubprocessError):
        return ""
    if rev.returncode != 0:
        return ""
    changes = ", with local changes" if dirty.stdout.strip() else ""
    return f" (git {rev.stdout.strip()}{changes})"


def cmd_info(args):
    import cffi
    import numpy

    import pyphia_lite._kernels as kernels
    from pyphia_lite import __version__
    from pyphia_lite._ffi import BUILT_HASH, lib

    print(f"pyphia_lite {__version__}{source_revision()}  (what each release brought: "
          f"CHANGELOG.md)")
    print(f"python      {platform.python_version()} ({sys.executable})")
    print(f"numpy       {numpy.__version__}")
    print(f"cffi        {cffi.__version__}")
    print(f"kernels     {kernels.__file__}")
    print(f"sources     {BUILT_HASH}")
    native = os.environ.get("PYPHIA_NATIVE", "") not in ("", "0")
    print(f"flags       -std=c99 -O3{' -march=native' if native else ''} "
          f"(set PYPHIA_NATIVE=1 at build time for -march=native)")
    del lib
    try:
        import mpi4py

        print(f"mpi4py      {mpi4py.__version__}")
        from mpi4py import MPI

        print(f"MPI         {MPI.Get_library_version().splitlines()[0].strip()}")
    except ImportError:
        print("MPI         not installed (pip install 'pyphia_lite[mpi]')")
    return 0


def cmd_list(args):
    from pyphia_lite import scenes

    if args.scenes:
        texts = [scenes.describe(name, args.method) for name in args.scenes]
        print("\n\n".join(texts))
        return 0
    width = max(len(n) for n in scenes.names())
    for name in scenes.names():
        impl = scenes.entries(name)
        methods = [m for m in impl if m is not None]
        entry = scenes.resolve(name)
        suffix = f"  [method={'|'.join(methods)}]" if methods else ""
        print(f"{name:{width}s}  {entry.summary}{suffix}")
    print("\npython -m pyphia_lite list SCENE: its parameters (default, unit, meaning) and "
          "the cost of its default run")
    return 0


def check_plot_path(path, option="--plot"):
    """Refuse, before the run, a ``--plot`` file matplotlib cannot write (its format
    from the suffix; ``--gif``: an animated GIF); create its folder, as ``--out`` does."""
    from pathlib import Path

    suffix = Path(path).suffix.lower().lstrip(".")
    import matplotlib

    matplotlib.use("Agg")  # a command line draws off screen, display or not
    from matplotlib.figure import Figure

    formats = {"gif"} if option == "--gif" else Figure().canvas.get_supported_filetypes()
    if suffix not in formats:
        example = "run.gif" if option == "--gif" else "run.png"
        raise InputError(f"{option} {path}: the file's suffix names no picture format "
                         f"matplotlib writes here; use one of .{', .'.join(sorted(formats))} "
                         f"(e.g. {example})")
    try:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{option} {path}: cannot create its folder: {exc}") from None


def cmd_run(args):
    from pyphia_lite.parallel import parallel_world

    comm = parallel_world()
    if comm is None:
        return _run(args, None)
    from pyphia_lite.parallel.comm import abort_on_error

    with abort_on_error(comm, passing=(InputError,)):  # a bad parameter: on every rank
        return _run(args, comm)


def _run(args, comm):
    from pyphia_lite import scenes, tasks
    from pyphia_lite.parallel import PARALLEL_KEYS

    rank0 = comm is None or comm.Get_rank() == 0
    name = args.scene
    method = None
    if args.plot:
        check_plot_path(args.plot)  # before the run, not after it
    if args.gif:
        if comm is not None:
            raise InputError("--gif draws the frames serially: run without mpiexec, or draw "
                             "them from the file afterwards, plot.save_animation(s.picture() "
                             "for s in restart.replay('RUN.h5'))")
        check_plot_path(args.gif, "--gif")
    if args.restart:
        from pyphia_lite.restart import read_header, resume

        file_scene, file_params = read_header(args.restart)
        if name not in (None, file_scene):
            raise InputError(f"--restart {args.restart} holds scene {file_scene!r}, not "
                             f"{name!r}")
        name, method = file_scene, file_params.get("method")
    elif name is None:
        raise InputError("run needs a SCENE (see `python -m pyphia_lite list`) or "
                         "--restart FILE.h5")
    rest = []
    for pair in args.set or []:
        if pair.startswith("method="):
            method = pair.split("=", 1)[1]
        else:
            rest.append(pair)
    defaults = scenes.defaults(name, method)
    extra = {k: v for k, v in PARALLEL_KEYS.items() if k not in defaults}
    params = parse_sets(rest, {**defaults, **extra}, scene=name, method=method,
                        extra=list(extra))
    parallel = {k: params.pop(k) for k in extra if k in params}
    if method is not None:
        params["method"] = method
    if args.threads:
        tasks.set_threads(args.threads)  # per rank under MPI
    elif comm is not None:  # the node's cores shared by its ranks (ranks x threads <= cores)
        from pyphia_lite.parallel.comm import threads_per_rank

        tasks.set_threads(threads_per_rank(comm))
    state = None
    if args.restart:
        sim, state = resume(args.restart, params)
    else:
        sim = scenes.create(name, **params)
    snapshots = args.snapshots or (state or {}).get("snapshots") or 10
    out = args.out or args.restart or f"{name}.h5"
    mode = "a" if args.restart and os.path.realpath(out) == os.path.realpath(args.restart) \
        else "w"
    if mode == "a" and rank0 and not args.quiet:
        print(f"restart: appending the new snapshots to {out}, the file restarted from "
              f"(--out NEW.h5 writes them to a new file instead)")
    if comm is not None:
        from pyphia_lite.parallel import decompose

        decompose(sim, comm, state=state, **parallel)
    progress = rank0 and (not args.quiet) and sys.stderr.isatty()
    try:
        if comm is None:
            sim.run(out=out, snapshots=snapshots, progress=progress, mode=mode)
        else:  # from here on an error on one rank alone aborts the job: no hang
            from pyphia_lite.parallel.comm import abort_on_error

            with abort_on_error(comm):
                sim.run(out=out, snapshots=snapshots, progress=progress, mode=mode)
    except DivergenceError as exc:
        if rank0:
            print(f"error: {exc}", file=sys.stderr)
            print(f"the snapshots written so far are in {out}", file=sys.stderr)
        return 3
    if rank0 and not args.quiet:
        print(f"{name}: {sim.step_count} steps to t = {sim.time:.6g}")
        if comm is not None:
            dec = sim.decomposition
            threads = tasks.default().threads
            print(f"{comm.Get_size()} ranks x {threads} thread{'s' if threads > 1 else ''}, "
                  f"load={dec.load}, balance={dec.balance}: imbalance max/avg "
                  f"{dec.imbalance:.3f} at the last step, {dec.rebalances} rebalances, "
                  f"{dec.migrations} migrations (per step in {out}:/timings)")
        print(f"wrote {out} and {os.path.splitext(out)[0]}.xdmf")
    if args.plot and rank0:
        from pyphia_lite import plot

        if comm is None:
            plot.save(sim, args.plot)
        else:  # the gathered last snapshot, coloured by owning rank
            from pyphia_lite import io

            with io.load(out) as run:
                snap = run[-1]
                ax = plot.ownership(snap[snap.sets[0]], snap.attrs.get("generators"),
                                    units=sim.units, title=ownership_title(sim, comm, snap))
            plot.save(ax, args.plot)
        if not args.quiet:
            print(f"wrote {args.plot}")
    if args.gif:  # one frame per snapshot of the file, each drawn as --plot draws the end
        from pyphia_lite import plot
        from pyphia_lite.restart import replay

        frames = plot.save_animation((s.picture() for s in replay(out)), args.gif)
        if not args.quiet:
            print(f"wrote {args.gif} ({frames} frames, one per snapshot)")
    return 0


def ownership_title(sim, comm, snap):
    """``"sedov · SPH · ownership of 2 ranks · t = 0.1 · imbalance 1.02"``."""
    from pyphia_lite.plot import time_text

    dec = sim.decomposition
    return (f"{sim.scene} · {sim.method_label} · {snap.sets[0]} owned by {comm.Get_size()} "
            f"ranks · {time_text(snap.time, sim.units)} · load={dec.load}, imbalance "
            f"{dec.imbalance:.2f}")


#: the options of ``convert`` (``--set key=value``) and their defaults
CONVERT_KEYS = {"per_cell": 2, "limiter": "mc", "variant": "conservative"}


def convert_file(path, to, options=None, out=None):
    """Convert the last snapshot of the run in ``path`` into the other method and write
    ``out`` (default ``<path>_<to>.h5``), restartable with ``run --restart``.  Returns
    ``(out, report)``."""
    import json

    from pyphia_lite import io
    from pyphia_lite.coupling.convert import convert_simulation
    from pyphia_lite.restart import read_header, resume

    opts = {**CONVERT_KEYS, **(options or {})}
    if to not in ("particles", "cells"):
        raise InputError(f"--to must be 'particles' or 'cells', got {to!r}")
    scene, params = read_header(path)
    sim, state = resume(path)
    member = getattr(sim, "current", sim)  # a switched run converts its present member
    have = set(member.sets)
    if to == "particles" and "cells" not in have or to == "cells" and "particles" not in have:
        raise InputError(f"{path}: the last snapshot holds {sorted(have)}; --to {to} converts "
                         f"{'cells' if to == 'particles' else 'particles'}")
    new, report = convert_simulation(member, to, per_cell=int(opts["per_cell"]),
                                     limiter=opts["limiter"], variant=opts["variant"])
    header = {"source": scene, "source_parameters": params, "to": to,
              "per_cell": int(opts["per_cell"]), "limiter": opts["limiter"],
              "t_end": float(sim.t_end), "backend": getattr(member, "backend", "c")}
    if to == "cells":
        h = float(new.cells.data["size"]["value"][0])
        header.update(lower=tuple(float(v) for v in new.lower),
                      upper=tuple(float(v) for v in new.upper),
                      shape=tuple(int(round((u - lo) / h)) for lo, u in zip(new.lower,
                                                                              new.upper)),
                      boundary=json.dumps(new.boundary))
    with io.load(path) as run:
        attrs = dict(run[-1].attrs)
    if "output_origin" in attrs:
        new._schedule = (float(attrs["output_origin"]), float(attrs.get("output_t_end",
                                                                         sim.t_end)),
                         int(attrs.get("output_snapshots", 10)))
    out = out or f"{os.path.splitext(path)[0]}_{to}.h5"
    if os.path.realpath(out) == os.path.realpath(path):
        raise InputError("--out must name a new file (the run's own file stays as it is)")
    from pyphia_lite.io import SnapshotWriter

    snap_attrs = new.snapshot_attrs()
    snap_attrs["conversion"] = json.dumps({"before": report.before, "after": report.after,
                                           "kinetic_to_internal": report.kinetic_to_internal,
                                           "counts": report.counts}, default=str)
    with SnapshotWriter(out, scene="converted", parameters=header,
                        meshes=new.output_meshes()) as writer:
        writer.write(new.step_count, new.time, new.output_sets(), attrs=snap_attrs)
    del state
    return out, report


def cmd_convert(args):
    options = parse_sets(args.set, CONVERT_KEYS)
    out, report = convert_file(args.run, args.to, options, args.out)
    if not args.quiet:
        print(report)
        print(f"wrote {out}; continue with: python -m pyphia_lite run --restart {out}")
    return 0


def build_parser():
    p = argparse.ArgumentParser(prog="python -m pyphia_lite",
                                description="SPH, Euler FVM and Lagrange FEM scenes")
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("info", help="versions, compiler flags, kernel module, MPI library")
    ls = sub.add_parser("list", help="the scenes, one line each; list SCENE: its "
                                     "parameters and the cost of its default run")
    ls.add_argument("scenes", nargs="*", metavar="SCENE",
                    help="show every parameter of these scenes (name, default, unit, "
                         "meaning) and the rough cost of their default runs")
    ls.add_argument("--method", help="only this method of the scenes")
    r = sub.add_parser("run", help="run a scene", add_help=False,
                       description="Run a scene. `run SCENE --help` lists the scene's "
                                   "parameters below these options.")
    r.add_argument("-h", "--help", action="store_true",
                   help="show this help (with SCENE: also the scene's parameters) and exit")
    r.add_argument("scene", nargs="?", help="scene name (optional with --restart)")
    r.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="a scene parameter (see `list SCENE`), or method=M")
    r.add_argument("--out", help="output HDF5 file (default SCENE.h5; with --restart: the "
                                 "restarted file itself); its folder is created")
    r.add_argument("--plot", metavar="FILE.png",
                   help="write a picture of the final state (its folder is created, its "
                        "format checked before the run)")
    r.add_argument("--gif", metavar="FILE.gif",
                   help="write an animation of the run, one frame per snapshot (each drawn as "
                        "--plot draws the end; serial runs)")
    r.add_argument("--threads", type=int, help="threads of the task manager (per rank under "
                                               "MPI; default: the cores shared by the ranks)")
    r.add_argument("--snapshots", type=int, default=None,
                   help="number of output times (default 10, or the restarted run's)")
    r.add_argument("--restart", metavar="FILE.h5",
                   help="resume from the last snapshot of FILE.h5 (any number of ranks); "
                        "without --out the new snapshots are APPENDED to FILE.h5 itself, "
                        "with --out NEW.h5 they go to a new file")
    r.add_argument("--quiet", action="store_true", help="no progress bar, no messages")
    r.set_defaults(parser=r)
    c = sub.add_parser("convert", help="convert a run's last snapshot to the other method")
    c.add_argument("run", metavar="RUN.h5", help="the run's output file")
    c.add_argument("--to", required=True, choices=("particles", "cells"),
                   help="particles (cells -> SPH) or cells (particles -> Euler)")
    c.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help=f"a conversion option: {', '.join(CONVERT_KEYS)}")
    c.add_argument("--out", help="the new file (default RUN_<to>.h5)")
    c.add_argument("--quiet", action="store_true", help="no messages")
    return p


def run_help(args):
    """``run --help``: the options, and with a scene its parameters (from the registry)."""
    text = args.parser.format_help()
    if args.scene:
        from pyphia_lite import scenes

        method = next((p.split("=", 1)[1] for p in args.set or []
                       if p.startswith("method=")), None)
        text += "\n" + scenes.describe(args.scene, method) + "\n"
    print(text, end="")
    return 0


def main(argv=None):
    args = build_parser().parse_args(argv)
    handler = {"info": cmd_info, "list": cmd_list, "run": cmd_run,
               "convert": cmd_convert}[args.command]
    if args.command == "run" and args.help:
        handler = run_help
    try:
        return handler(args)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())


__all__ = ["main", "parse_value", "parse_sets", "convert_file"]
