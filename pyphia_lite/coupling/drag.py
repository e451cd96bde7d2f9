r"""A drag between two members that fill the same space: momentum exactly, heat to the carrier.

Contract
--------
:class:`Drag` is a :class:`~pyphia_lite.coupling.coupled.Coupler` between a *carrier*
(a gas, e.g. the Euler cells) and a *dispersed* phase (e.g. SPH dust particles) of a
:class:`~pyphia_lite.coupling.coupled.Coupled` run -- the linear drag of a dusty gas
(Laibe & Price 2011, MNRAS 418, 1491, eq. 2 and 6), with a constant drag coefficient
:math:`K` [kg m^-3 s^-1]:

.. math:: \rho_d \dot{\mathbf v} = K (\mathbf u - \mathbf v), \qquad
          \rho_g \dot{\mathbf u} = -K (\mathbf u - \mathbf v),

discretised pair by pair.  An element a of the dispersed set and an element b of the
carrier closer than the support :math:`2 h` interact with the force (on a; -F on b)

.. math:: \mathbf F_{ab} = K\, V_a V_b\, W(|\mathbf x_a - \mathbf x_b|, h)\,
          (\mathbf u_b - \mathbf v_a),

:math:`V = m / \rho` (:meth:`~.Simulation.element_masses` over the ``density`` field), :math:`W` the
cubic spline (:mod:`pyphia_lite.methods.kernels_sph`), so that the force on a is
:math:`K V_a (\tilde{\mathbf u}(\mathbf x_a) - \mathbf v_a)` with :math:`\tilde{\mathbf
u} = \sum_b V_b W_{ab} \mathbf u_b` the kernel estimate of the gas velocity (weights
that sum to :math:`\sum_b V_b W_{ab} \approx 1`).  The drag dissipates
:math:`Q_{ab} = \mathbf F_{ab}\cdot(\mathbf u_b - \mathbf v_a) \ge 0`, handed to the
carrier element b as power (its internal energy).

Why pairs and not ``sample``: a force from the carrier sampled at a, with its reaction
put back by the carrier's own weights, is equal and opposite only where both sides use
the same weights of the same pair.  Here one search of the held dispersed rows against
the held carrier rows finds every pair with an own partner, and a pair whose partners
live on two ranks (or that meets a periodic image) is found on both, from the same
numbers in the same order, so the forces are equal and opposite bit for bit and total
momentum is conserved to round-off serially and under MPI (the ranks hold every
partner of their own elements: :meth:`Drag.exchange_reach` asks the halo of each set
for its elements within :math:`2h` of the other set's own elements, which drift away
from the rank's region between migrations; :math:`2h` must not exceed either set's
``horizon``, checked every step).  Own elements and other ranks' elements
(``exchanged_aliens``) are matter; of a method's boundary ghosts only the periodic images
(beyond a periodic side of ``box``) are: wall mirrors and ghost cells are left out on
both sides (``box=None``: every ghost is an image).  The total energy changes by the members'
booked ``external_work``: the force pair's work plus the heat.  The heat is taken at
the start of the step while the methods book the work at the step's mean velocities, so
the two differ by :math:`O(\Delta t^2)`; :meth:`Drag.settle` measures the difference
after every step (``energy_pending`` in the books) and takes it out of the next step's
heat, so that the members' total energy minus ``energy_pending`` stays the start's to
round-off.

The coupler uses of the members the method contract only: ``refresh_aliens`` (fresh
copies of the partners), ``element_masses``, the public records and ``add_external``.
"""

import numpy as np

from pyphia_lite.coupling.coupled import Coupler
from pyphia_lite.data.types import columns
from pyphia_lite.errors import InputError


class Drag(Coupler):
    """Linear drag between ``dispersed`` and ``carrier`` (see the module).

    Parameters
    ----------
    dispersed, carrier : str
        Element-set names in the coupled run (e.g. ``"particles"``, ``"cells"``).
    K : float
        Drag coefficient [kg m^-3 s^-1]: the stopping time of the relative velocity is
        :math:`t_s = 1 / (K (1/\\rho_d + 1/\\rho_g))`.
    h : float
        Kernel length of the pairs (support 2h): at most half of either set's horizon.
    box : (lower, upper, periodic), optional
        The domain: which boundary ghosts are periodic images (the others take no part).
    name : str
        The coupler's name in ``totals()``.
    """

    def __init__(self, dispersed, carrier, *, K, h, box=None, name="drag"):
        super().__init__()
        if not K >= 0 or not h > 0:
            raise InputError(f"Drag: K must be >= 0 and h > 0, got K={K!r}, h={h!r}")
        self.dispersed, self.carrier = dispersed, carrier
        self.K, self.h, self.name = float(K), float(h), name
        self.box = box
        if box is not None:
            self._open_books(len(box[0]))

    def _open_books(self, dim):
        """Every book at 0 (the same keys on every rank: the totals are reductions)."""
        for k in "xyz"[:dim]:
            for name in (self.dispersed, self.carrier):
                self.books.setdefault(f"momentum_{k}_to_{name}", 0.0)
        self.books.setdefault(f"heat_to_{self.carrier}", 0.0)
        self.books.setdefault("energy_pending", 0.0)

    def _held(self, member, set_name):
        """(own count, coords, velocity, volume, mask of matter) of the held rows."""
        storage = member.sets[set_name]
        arr = storage.with_aliens
        for field in ("coords", "velocity", "density"):
            if field not in arr.dtype.names:
                raise InputError(f"Drag: set {set_name!r} has no field {field!r}")
        x, v = columns(arr, "coords"), columns(arr, "velocity")
        vol = member.element_masses(set_name)[: len(arr)] / arr["density"]["value"]
        real = np.ones(len(arr), dtype=bool)
        if self.box is not None:  # boundary ghosts: periodic images only
            lower, upper, periodic = self.box
            first = storage.n_own + member.exchanged_aliens.get(set_name, 0)
            g = x[first:]
            image = np.zeros(len(g), dtype=bool)
            for d in range(x.shape[1]):
                beyond = (g[:, d] < lower[d]) | (g[:, d] > upper[d])
                if periodic[d]:
                    image |= beyond
                else:
                    image &= ~beyond
            real[first:] = image
        return storage.n_own, x, v, vol, real

    def exchange_reach(self):
        """Each set's aliens within the support 2h of the other set's own elements."""
        return [(self.carrier, self.dispersed, 2.0 * self.h),
                (self.dispersed, self.carrier, 2.0 * self.h)]

    def _check_reach(self, coupled, member, set_name):
        arr = member.sets[set_name].with_aliens
        if "horizon" not in arr.dtype.names:
            return
        local = float(arr["horizon"]["value"][: member.sets[set_name].n_own].min(initial=np.inf))
        reach = float(coupled.reducer.min(local))
        if 2.0 * self.h > reach * (1.0 + 1e-12):
            raise InputError(f"Drag {self.name!r}: the pair support 2h = {2 * self.h:.6g} "
                             f"exceeds the horizon {reach:.6g} of set {set_name!r} (the "
                             f"halo a rank holds): lower h")

    def _pairs(self, xd, rd, nd, xc, rc, nc):
        """The pairs (dispersed row a, carrier row b) closer than 2h of which a or b is own
        (held rows of real matter: one search of the dispersed against the carrier), and
        their kernel values."""
        from pyphia_lite.methods.kernels_sph import get_kernel
        from pyphia_lite.neighbors import cross_list

        qa = None if rd.all() else np.flatnonzero(rd)  # (all real: no copies)
        sb = None if rc.all() else np.flatnonzero(rc)
        nl = cross_list(xd if qa is None else xd[qa], 2.0 * self.h,
                        xc if sb is None else xc[sb], rule="gather", return_distances=True)
        i, j = nl.pairs()
        a, b = (i if qa is None else qa[i]), (j if sb is None else sb[j])
        keep = (a < nd) | (b < nc)
        return a[keep], b[keep], get_kernel("cubic").w(nl.distances[keep], self.h, xd.shape[1])

    def exchange(self, coupled, dt):
        """The drag forces (and the heat) of the coming step on both sets' own rows."""
        md, mc = coupled.member_of(self.dispersed), coupled.member_of(self.carrier)
        for member, name in ((md, self.dispersed), (mc, self.carrier)):
            member.refresh_aliens(name)  # the partners' present state
            self._check_reach(coupled, member, name)
        nd, xd, vd, Vd, rd = self._held(md, self.dispersed)
        nc, xc, uc, Vc, rc = self._held(mc, self.carrier)
        self._open_books(xd.shape[1])
        # every pair once; the force on a is F, on b -F, computed from the same numbers on
        # the rank of a and on the rank of b (component by component: 1D gathers)
        a, b, w = self._pairs(xd, rd, nd, xc, rc, nc)
        s = self.K * Vd[a] * Vc[b] * w
        on_a, on_b = a < nd, b < nc
        a_own, b_own = a[on_a], b[on_b]
        dim = xd.shape[1]
        force_d, force_c = np.empty((nd, dim)), np.empty((nc, dim))
        q = np.zeros(len(a))
        for k in range(dim):
            du = np.ascontiguousarray(uc[:, k])[b] - np.ascontiguousarray(vd[:, k])[a]
            F = s * du
            force_d[:, k] = np.bincount(a_own, F[on_a], minlength=nd)
            force_c[:, k] = -np.bincount(b_own, F[on_b], minlength=nc)
            q += F * du
        heat = np.bincount(b_own, q[on_b], minlength=nc)
        # the energy the last step's sources left over (``settle``) goes back with the heat
        red = coupled.reducer
        pending = float(red.sum(self.books.get("energy_pending", 0.0)))
        q_total = float(red.sum(float(heat.sum())))
        if pending != 0.0 and q_total > 0.0 and dt > 0:
            heat = heat - (pending / dt) * (heat / q_total)
        md.add_external(self.dispersed, "force", force_d)
        mc.add_external(self.carrier, "force", force_c)
        mc.add_external(self.carrier, "power", heat)
        axes = "xyz"
        for k in range(force_d.shape[1]):
            self.book(f"momentum_{axes[k]}_to_{self.dispersed}", dt * force_d[:, k].sum())
            self.book(f"momentum_{axes[k]}_to_{self.carrier}", dt * force_c[:, k].sum())
        self.book(f"heat_to_{self.carrier}", dt * heat.sum())
        self._step = (md.sets[self.dispersed].data["id"].copy(), vd[:nd].copy(), force_d,
                      mc.sets[self.carrier].data["id"].copy(), uc[:nc].copy(), force_c,
                      dt * float(heat.sum()))

    def settle(self, coupled, dt):
        r"""After the members' step: the energy this step's sources put into the members,
        :math:`r = \sum_a \mathbf F_a\cdot\bar{\mathbf v}_a \Delta t - \sum_b \mathbf
        F_b\cdot\bar{\mathbf u}_b \Delta t + Q \Delta t` (the work the methods book at
        the step's mean velocities, and the heat), which a drag must not create: it is
        added to ``energy_pending`` (the members' total energy exceeds the start's by
        exactly this) and taken out of the next step's heat."""
        ids_d, v0, Fd, ids_c, u0, Fc, q = self._step
        md, mc = coupled.member_of(self.dispersed), coupled.member_of(self.carrier)
        work = q
        for member, name, ids, w0, F in ((md, self.dispersed, ids_d, v0, Fd),
                                         (mc, self.carrier, ids_c, u0, Fc)):
            own = member.sets[name].data
            w1 = columns(own, "velocity")
            if not np.array_equal(own["id"], ids):  # the method reordered its rows
                w1 = w1[np.argsort(own["id"], kind="stable")][np.argsort(np.argsort(ids))]
            work += dt * float((F * 0.5 * (w0 + w1)).sum())
        red = coupled.reducer
        total = float(red.sum(work)) + float(red.sum(self.books.get("energy_pending", 0.0)))
        self.books["energy_pending"] = total if red.rank == 0 else 0.0
