"""Halos the size of the boundary (issue 20), under mpiexec.

* every pair an own element needs (``|x_i - x_j| < max(R_i, R_j)``, periodic images
  included) finds its partner among the aliens, after elements moved and the plans
  were kept or rebuilt;
* a hot element with a large horizon widens the halo only around itself, not along
  the whole boundary (as one global width from the largest horizon did);
* a kept plan refreshes exactly the fields it names (the others stay), and a migration
  in which no element changes rank keeps the plans;
* the bytes a step sends grow with the boundary, not with the domain: twice the cells
  per axis, twice the bytes (four times the cells).
"""

import h5py
import numpy as np
import pytest
from mpi_helpers import SCRIPTS, mpirun

pytestmark = pytest.mark.mpi


def halo_state(tmp_path, ranks, scene, sets, steps=0, opts=(), hot=None, migrate=False):
    out = tmp_path / f"halo_{len(list(tmp_path.iterdir()))}.npz"
    args = [SCRIPTS / "halo_check.py", scene, out, "--steps", steps]
    for s in sets:
        args += ["--set", s]
    for o in opts:
        args += ["--opt", o]
    if hot is not None:
        args += ["--hot", hot[0], "--factor", hot[1]]
    if migrate:
        args += ["--migrate"]
    proc = mpirun(ranks, *args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = np.load(out)
    return [{k: data[f"{k}_{r}"] for k in ("ids", "x", "R", "halo", "margin", "sent", "moved",
                                           "kept")}
            for r in range(int(data["ranks"]))]


def needed(state, me, box=None):
    """The ids of other ranks' elements that rank ``me``'s elements reach (brute force,
    periodic images along every axis of ``box`` (lo, hi) when given)."""
    mine = state[me]
    shifts = [np.zeros(mine["x"].shape[1])]
    if box is not None:
        L = box[1] - box[0]
        grid = np.array(np.meshgrid(*[[-L, 0.0, L]] * len(shifts[0]))).reshape(len(shifts[0]),
                                                                                -1).T
        shifts = list(grid)
    out = []
    for r, other in enumerate(state):
        if r == me or not len(other["ids"]):
            continue
        reach = np.zeros(len(other["ids"]), dtype=bool)
        for s in shifts:
            d = np.sqrt((((mine["x"][:, None, :] - other["x"][None, :, :] - s)) ** 2).sum(-1))
            reach |= (d < np.maximum(mine["R"][:, None], other["R"][None, :])).any(axis=0)
        out.append(other["ids"][reach])
    return np.concatenate(out) if out else np.zeros(0, np.int64)


@pytest.mark.parametrize("scene,sets,ranks,box", [
    ("clustered", ["n=600", "t_end=1.0"], 3, None),            # walls, a blob expanding
    ("sedov", ["n=24", "t_end=1.0"], 3, (-0.5, 0.5)),         # SPH, a periodic box
])
def test_every_needed_pair_finds_its_partner(tmp_path, scene, sets, ranks, box):
    state = halo_state(tmp_path, ranks, scene, sets, steps=6)
    for me in range(ranks):
        missing = np.setdiff1d(needed(state, me, box), state[me]["halo"])
        assert not len(missing), f"rank {me} lacks {missing[:10]}"


def test_a_migration_that_moves_nothing_keeps_the_plans(tmp_path):
    # the symmetric periodic blast: generators follow their elements by ~0, no element
    # changes rank; the plans stay (their version), and still cover every pair
    box = (-0.5, 0.5)
    state = halo_state(tmp_path, 2, "sedov", ["n=24", "t_end=1.0"], steps=4, migrate=True)
    assert sum(int(s["moved"]) for s in state) == 0
    assert all(bool(s["kept"]) for s in state)
    for me in range(2):
        missing = np.setdiff1d(needed(state, me, box), state[me]["halo"])
        assert not len(missing), f"rank {me} lacks {missing[:10]}"


def test_a_hot_element_widens_the_halo_only_around_itself(tmp_path):
    # 2000 particles spread evenly, two static regions split at x = 0.5; the particle
    # nearest the middle of the boundary gets 8 times the others' horizon
    sets = ["n=2000", "fraction=0", "t_end=1.0"]
    opts = ["balance=0", "generators=0.25,0.5,0.75,0.5"]
    base = halo_state(tmp_path, 2, "clustered", sets, opts=opts)
    x = np.concatenate([s["x"] for s in base])
    ids = np.concatenate([s["ids"] for s in base])
    hot = int(ids[np.argmin(((x - [0.5, 0.5]) ** 2).sum(axis=1))])
    wide = halo_state(tmp_path, 2, "clustered", sets, opts=opts, hot=(hot, 8.0))
    R_hot = max(s["R"][s["ids"] == hot].max(initial=0.0) for s in wide)
    R = np.median(base[0]["R"])
    grown = sum(len(w["halo"]) - len(b["halo"]) for w, b in zip(wide, base))
    for me in range(2):
        assert not len(np.setdiff1d(needed(wide, me), wide[me]["halo"]))
    # the particles within the hot one's reach (and a skin), against a strip of the
    # hot horizon's width along the whole boundary (one global width)
    margin = wide[0]["margin"]
    near = int((np.sqrt(((x - x[ids == hot]) ** 2).sum(axis=1)) < R_hot + margin).sum())
    strip = int((np.abs(x[:, 0] - 0.5) < R_hot).sum() - (np.abs(x[:, 0] - 0.5) < R).sum())
    assert 0 < grown <= near
    assert grown < 0.35 * strip, (grown, near, strip)


def sent_per_step(tmp_path, n):
    out = tmp_path / f"sedov{n}.h5"
    proc = mpirun(2, "-m", "pyphia_lite", "run", "sedov", "--set", "method=fvm",
                  "--set", f"n={n}", "--set", "t_end=0.004", "--set", "load=count",
                  "--set", "balance=0", "--snapshots", "1", "--out", out, "--quiet",
                  cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    with h5py.File(out) as f:
        t = f["timings"][()]
    steady = t[(t["step"] > 1) & (t["migrated"] == 0)]
    assert len(steady) >= 4
    per_step = [steady["sent_bytes"][steady["step"] == s].sum() for s in np.unique(steady["step"])]
    assert np.ptp(per_step) == 0  # a kept plan sends the same records every step
    return per_step[0]


def test_bytes_sent_per_step_grow_with_the_boundary(tmp_path):
    small, large = sent_per_step(tmp_path, 40), sent_per_step(tmp_path, 80)
    assert small > 0
    assert 1.8 <= large / small <= 2.2, (small, large)  # the domain grew by 4


def test_a_kept_plan_refreshes_exactly_the_named_fields():
    # the field subset travels as a few runs of words (exchange._runs_datatype): the
    # named fields arrive equal, the others keep the first full transfer's values
    proc = mpirun(2, SCRIPTS / "field_subset.py", timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
    assert "field_subset: ok" in proc.stdout
