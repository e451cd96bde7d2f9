"""The coupled loop (coupling/coupled.py) and its first coupler, the drag of the dustybox
scene (coupling/drag.py): members alone == members in a Coupled without couplers (bit
for bit), conservation to round-off with the drag, the exact DUSTYBOX decay, restart,
divergence naming the member, set-name clashes, the command line."""

import subprocess
import sys

import numpy as np
import pytest

from pyphia_lite import io, scenes
from pyphia_lite.coupling.coupled import Coupled, Coupler, MemberDivergence
from pyphia_lite.errors import DivergenceError, InputError
from pyphia_lite.restart import resume


def _records_equal(a, b):
    """Every field of two record arrays equal bit for bit (NaN == NaN)."""
    assert a.dtype == b.dtype and len(a) == len(b)
    for name in a.dtype.names:
        x, y = a[name], b[name]
        if x.dtype.names:
            for c in x.dtype.names:
                np.testing.assert_array_equal(x[c], y[c], err_msg=f"{name}.{c}")
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)


def _members():
    """Two 2D members with their own dynamics: an Euler and an SPH Sedov blast."""
    return {"gas": scenes.create("sedov", method="fvm", n=16, t_end=0.01),
            "blast": scenes.create("sedov", method="sph", n=12, t_end=0.01)}


def test_independent_members_equal_each_member_alone():
    """No coupler: the coupled run takes the smallest stable step of the two, and each
    member ends bit for bit where it ends alone, driven by the same steps."""
    coupled = Coupled(_members(), [], scene="pair")
    dts = []
    for _ in range(12):
        dts.append(coupled.step())
    alone = _members()
    for name, member in alone.items():
        for dt in dts:
            member.step(dt)
        for set_name, storage in member.sets.items():
            _records_equal(coupled.members[name].sets[set_name].data, storage.data)
        assert coupled.members[name].last_dt == member.last_dt
    assert coupled.time == pytest.approx(sum(dts))
    # the step is the smallest of the members' own
    probe = _members()
    assert dts[0] == min(m.next_dt() for m in probe.values())
    totals = coupled.totals()
    assert totals["mass"] == pytest.approx(totals["gas.mass"] + totals["blast.mass"], rel=1e-15)


def test_set_name_clash_is_an_error():
    a = scenes.create("sedov", method="sph", n=8)
    b = scenes.create("sedov", method="sph", n=8)
    with pytest.raises(InputError, match="element set 'particles' belongs to member 'a' and "
                                         "to member 'b'"):
        Coupled({"a": a, "b": b})
    with pytest.raises(InputError, match="share one dimension"):
        Coupled({"a": a, "b": scenes.create("riemann", method="fvm", n=20)})


def test_switched_run_as_a_member_is_a_clear_error():
    """A Switched run would never switch under the outer clock (its advance is its
    member's) and would change its sets under the coupled run: refused, naming it."""
    switched = scenes.create("three_materials", n=8, switch_at=0.05)
    dust = scenes.create("sedov", method="sph", n=8)
    with pytest.raises(InputError, match="member 'mesh' is a Switched run .switch_at=0.05"):
        Coupled({"mesh": switched, "dust": dust})


class _Broken(Coupler):
    """A coupler that reaches a member through the contract only and breaks it."""

    name = "breaker"

    def __init__(self, at_step):
        super().__init__()
        self.at_step = at_step

    def exchange(self, coupled, dt):
        if coupled.step_count == self.at_step:
            gas = coupled.member_of("cells")
            n = gas.sets["cells"].n_own
            power = np.zeros(n)
            power[5] = -1e6  # an energy sink far beyond the cell's energy
            gas.add_external("cells", "power", power)


def test_divergence_in_one_member_stops_the_run_naming_it(tmp_path):
    sim = scenes.create("dustybox", n=12, cloud=0.25, t_end=0.2)
    sim.couplers.append(_Broken(at_step=3))
    out = tmp_path / "div.h5"
    with pytest.raises(MemberDivergence, match=r"member 'gas' \(FVM .*\): run diverged at "
                                               r"step 4.*cells element 5") as info:
        sim.run(out=out, snapshots=20)
    assert isinstance(info.value, DivergenceError) and info.value.element_set == "cells"
    with io.load(out) as run:  # the snapshots written so far stay readable
        assert len(run) >= 1 and sorted(run[0].sets) == ["cells", "particles"]


def test_drag_conserves_the_coupled_totals_to_round_off():
    """A dust cloud dragging gas at rest: mass and momentum constant to round-off; the
    drag creates no energy (the work its sources did on the members is its pending
    residual, to round-off); the books say what crossed, equal and opposite; the gas
    gained the heat."""
    sim = scenes.create("dustybox", n=16, cloud=0.3, t_end=0.2)
    t0 = sim.totals()
    sim.run()
    t1 = sim.totals()
    for k in ("mass", "momentum_x", "momentum_y"):
        assert abs(t1[k] - t0[k]) <= 1e-14 * t0["mass"], (k, t0[k], t1[k])
    work = t1["gas.external_work"] + t1["dust.external_work"]
    assert t1["external_work"] == work
    assert abs(work - t1["drag.energy_pending"]) <= 1e-14 * t0["energy"]
    assert abs(t1["drag.energy_pending"]) < 1e-3 * t1["drag.heat_to_cells"]
    moved = t1["drag.momentum_x_to_particles"]
    assert moved < -0.05 * t0["momentum_x"]  # the dust lost momentum to the gas ...
    assert t1["drag.momentum_x_to_cells"] == pytest.approx(-moved, rel=1e-13)
    assert t1["dust.momentum_x"] - t0["dust.momentum_x"] == pytest.approx(moved, rel=1e-12)
    assert t1["drag.heat_to_cells"] > 0  # ... and the lost kinetic energy went into heat
    # the members' own books: the Euler gas conserves energy exactly, so its change is
    # the external work; SPH's own leapfrog error is O(dt^2)
    gain = t1["gas.energy"] - t0["gas.energy"]
    assert gain == pytest.approx(t1["gas.external_work"], abs=1e-14 * t0["energy"])
    own = t1["dust.energy"] - t0["dust.energy"] - t1["dust.external_work"]
    assert abs(own) < 1e-6 * t0["dust.energy"]


def _dustybox_error(cfl):
    sim = scenes.create("dustybox", n=16, dim=1, cloud=0.0, cfl=cfl, K=2.0, t_end=0.5)
    sim.run()
    exact_d, exact_g = sim.exact_dustybox.velocities(sim.time)
    v = sim.sets["particles"].data["velocity"]["x"]
    u = sim.sets["cells"].data["velocity"]["x"]
    assert np.ptp(v) < 1e-12 and np.ptp(u) < 1e-12  # both phases stay uniform
    return abs((v.mean() - u.mean()) - (exact_d - exact_g)) / (exact_d - exact_g)


def test_dustybox_decays_as_the_exact_solution_at_first_order():
    """DUSTYBOX (Laibe & Price 2011): the relative velocity decays as exp(-t/t_s); the
    drag is explicit, so the error falls at first order with the step."""
    coarse, fine = _dustybox_error(0.3), _dustybox_error(0.15)
    assert fine < 0.025  # two stopping times, dt = t_s / 50
    assert 0.4 < fine / coarse < 0.6, (coarse, fine)


def test_restart_continues_bit_identically(tmp_path):
    whole = scenes.create("dustybox", n=12, cloud=0.3, t_end=0.1)
    whole.run(out=tmp_path / "whole.h5", snapshots=4)
    out = tmp_path / "part.h5"
    part = scenes.create("dustybox", n=12, cloud=0.3, t_end=0.1)
    part.run(out=out, snapshots=4, max_steps=whole.step_count // 2 + 1)
    assert part.time < 0.1
    again, state = resume(out)
    assert type(again) is Coupled and again.step_count == part.step_count
    again.run(out=out, snapshots=state["snapshots"], mode="a")
    assert again.step_count == whole.step_count
    for name in ("cells", "particles"):
        _records_equal(again.sets[name].data, whole.sets[name].data)
    t_a, t_w = again.totals(), whole.totals()
    for k in t_w:
        assert t_a[k] == pytest.approx(t_w[k], rel=1e-14, abs=1e-300), k


def test_command_line_run_restart_and_plot(tmp_path):
    out, png = tmp_path / "db.h5", tmp_path / "db.png"
    cmd = [sys.executable, "-m", "pyphia_lite", "run", "dustybox", "--set", "n=10",
           "--set", "cloud=0.3", "--set", "t_end=0.05", "--snapshots", "2", "--out",
           str(out), "--quiet"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    proc = subprocess.run([sys.executable, "-m", "pyphia_lite", "run", "--restart", str(out),
                           "--set", "t_end=0.08", "--plot", str(png), "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    with io.load(out) as run:
        assert run[-1].time == pytest.approx(0.08)
        assert sorted(run[-1].sets) == ["cells", "particles"]
    assert png.stat().st_size > 10_000


def test_a_collapsed_step_names_the_member_that_limits_it():
    sim = scenes.create("dustybox", n=10, cloud=0.3, t_end=0.1)
    sim.step()
    sim.members["dust"].sets["particles"].data["smoothing_length"]["value"][3] = 1e-30
    with pytest.raises(MemberDivergence, match=r"member 'dust' \(SPH\).*has dt = "):
        sim.step()


def _books_imbalance(box):
    sim = scenes.create("dustybox", n=12, cloud=0.0, boundary="walls", t_end=0.05)
    if not box:
        sim.couplers[0].box = None  # wall ghosts taken as partners
    sim.run()
    t = sim.totals()
    given, taken = t["drag.momentum_x_to_cells"], t["drag.momentum_x_to_particles"]
    return abs(given + taken) / abs(given)


def test_wall_ghosts_take_no_part_in_the_drag():
    """Between walls the methods' mirror ghosts are no matter: the drag leaves them out on
    both sides, and what the gas gains the dust loses, to round-off (with them: not)."""
    assert _books_imbalance(box=True) < 1e-13
    assert _books_imbalance(box=False) > 1e-3
