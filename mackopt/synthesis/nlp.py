"""The structured mixed H2/H-infinity synthesis NLP, solved by IPOPT through CasADi.

Decision variables: the controller parameters ``theta``, an epigraph variable ``tau`` (for
``combine="max"``), one epigraph variable per H-infinity objective, the unknown Gramian
entries of every H2 requirement (see :mod:`mackopt.synthesis.gramian`) and, when the
controller must be stable and its structure does not reduce that to bounds, the Cholesky
factor ``L`` of a Lyapunov certificate ``(Ak + a I) L L' + L L' (Ak + a I)' + I = 0``.

H-infinity requirements are imposed on a frequency grid: for each grid point the
closed-loop response ``G = P11 + P12 K (I - P22 K)^-1 P21`` of the weighted channel is
built from the plant's numeric response (NLP parameters, so the grid can change without
rebuilding) and the symbolic controller response ``K(jw)``. ``sigma_max(G) <= gamma`` is
imposed exactly and smoothly as ``e_k(gamma^2 I - H) >= 0`` for the elementary symmetric
functions of the eigenvalues of ``H = G G^H`` (or ``G^H G``, the smaller), obtained from
traces of powers by Newton's identities.

After each solve the controller is verified exactly (:mod:`.verify`); where an exact
H-infinity norm exceeds its bound between grid points, the peak frequencies are added and
the problem re-solved warm-started (adaptive grid).

The pieces: the symbolic closed loop (:mod:`.transcription`), the H-infinity grid and the
tracked peaks (:mod:`.hinfgrid`), IPOPT monitoring (:mod:`.monitor`), what a start returns
(:mod:`.solution`); :class:`SynthesisSolver` assembles them and runs the starts.
"""

from __future__ import annotations

import time
from contextlib import contextmanager

import casadi as ca
import control
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from mackopt.errors import SolveError, StructureError
from mackopt.lti import hinf_norm, stable_poles
from mackopt.synthesis._worker import INITIAL_KEPT
from mackopt.synthesis.cplx import CMat
from mackopt.synthesis.eliminated import EliminatedH2, H2Callback
from mackopt.synthesis.gramian import GramianH2
from mackopt.synthesis.guard import StabilityGuard
from mackopt.synthesis.hinfgrid import (
    GridCall,
    HinfBlock,
    PeakTrack,
    controller_response_sx,
    frequency_grid,
    grid_peak,
    hermitian_entries,
    lft_response_sx,
    local_derivatives,
    off_axis_poles,
    on_grid,
    peak_cluster,
)
from mackopt.synthesis.monitor import DivergenceWatch
from mackopt.synthesis.peaks import ModalResponse, local_peaks
from mackopt.synthesis.plant import resonant_band
from mackopt.synthesis.regions import (
    PoleRequirement,
    PolynomialRegion,
    RegionCertificate,
    certificates,
)
from mackopt.synthesis.requirements import Requirement, SynthesisProblem
from mackopt.synthesis.solution import StartResult, reported_iterate
from mackopt.synthesis.stabilize import Stabilizer, observer_controller
from mackopt.synthesis.transcription import NLPLayout, closed_loop_sx, modal_plant
from mackopt.synthesis.verify import Verification, requirement_norm, verify
from mackopt.synthesis.weighting import weighted_channel_plant

__all__ = [
    "SynthesisSolver",
    "SolveError",
]


#: a stalled iterate whose exact H-infinity norm exceeds its bound by this factor exploits
#: a gap of the grid (a closed-loop resonance between grid points)
GAP_FACTOR = 2.0


class SynthesisSolver:
    """Builds the NLP of a :class:`SynthesisProblem` once; :meth:`solve` runs one start.

    Each start: warm start from the exact Gramians of the initial controller, IPOPT solve,
    exact verification, adaptive grid refinement.
    """

    def __init__(self, problem: SynthesisProblem):
        t0 = time.perf_counter()
        self._deadline: float | None = None  # of the start under way (solve)
        self.problem = problem
        opts = problem.options
        s = problem.structure
        self.structure = s
        theta = ca.SX.sym("theta", s.n_params)
        self.theta = theta
        Ak, Bk, Ck, Dk = s.matrices(theta)
        self._kfun = ca.Function("K", [theta], [Ak, Bk, Ck, Dk])
        nl = NLPLayout()
        self.max_frequency = self._max_frequency()
        disk = self.max_frequency is not None and opts.max_frequency_form == "disk" and s.n_a
        box = None if disk else self.max_frequency
        nl.add_x(theta, *s.bounds(problem.controller_stable, opts.controller_margin, box))
        t_scale = ca.SX.sym("t_scale")
        nl.add_p(t_scale)
        tau = ca.SX.sym("tau") if problem.combine == "max" else None
        if tau is not None:
            nl.add_x(tau, 0.0, np.inf)
        # objective terms (without tau) and epigraph constraints of each objective level
        f_terms: list = []

        def objective(level) -> None:
            r_weight, value = level
            if tau is not None:
                nl.add_g(tau - r_weight**2 * value / t_scale, 0.0, np.inf)
            else:
                f_terms.append(r_weight * value / t_scale)

        mx_terms_h2 = self._add_h2(nl, (Ak, Bk, Ck, Dk), objective, tau is not None)
        grid_specs = self._add_hinf_grid(nl, objective)
        self._grid_specs = grid_specs
        self._add_tracks(nl, grid_specs)
        self._add_controller_certificate(nl, Ak)
        self._add_pole_disk(nl, Ak, disk)
        # the loop's symbolic A (unweighted plant), for the pole regions and the guard
        dk_zero = s.strictly_proper and s.kind != "pid"
        Acl = ca.densify(closed_loop_sx(problem.plant, Ak, Bk, Ck, Dk, dk_zero)[0])
        self._add_regions(nl, Ak, Acl)
        if tau is not None:
            f = tau
        else:
            f = ca.sum1(ca.vertcat(*f_terms)) if f_terms else ca.SX(0)
        self._add_guard(Ak, Acl)
        self._finish(nl, f, mx_terms_h2)
        self._tau = tau is not None
        self.build_time_s = time.perf_counter() - t0
        self.n_gram_unknowns = sum(gr.nv for _, gr in self._h2)

    # ------------------------------------------------------------------ transcription
    def _add_h2(self, nl: NLPLayout, K: tuple, objective, has_tau: bool):
        """H2 requirements: Gramian equality constraints (``formulation = "gramian"`` or
        ``"full"``), or Lyapunov solves in the graph (``"eliminated"``: returns their MX
        terms, else None)."""
        problem, opts, theta = self.problem, self.problem.options, self.theta
        s = self.structure
        structured = opts.formulation == "gramian"
        eliminated = opts.formulation == "eliminated"
        dk_zero = s.strictly_proper and s.kind != "pid"
        self._h2: list[tuple[Requirement, GramianH2]] = []
        elim_channels: list = []
        self._elim_reqs: list[Requirement] = []
        for r in problem.requirements:
            if r.kind != "h2":
                continue
            wp = weighted_channel_plant(problem.plant, r)
            if structured:
                wp = modal_plant(wp)
            A, B, C, D = closed_loop_sx(wp, *K, dk_zero)
            self._check_feedthrough(r, D, theta)
            if eliminated:
                elim_channels.append((A, B, C))
                self._elim_reqs.append(r)
                if ca.depends_on(D, theta):
                    nl.add_g(ca.vec(D), 0.0, 0.0)
                continue
            gram = GramianH2(A, B, C, theta, structured=structured)
            self._h2.append((r, gram))
            lo = np.full(gram.nv, -np.inf)
            lo[gram.diag_var] = 0.0
            nl.add_x(gram.p, lo, np.inf)
            nl.add_p(gram.s, gram.q)
            nl.add_g(gram.residual, 0.0, 0.0)
            if ca.depends_on(D, theta):
                nl.add_g(ca.vec(D), 0.0, 0.0)
            if r.role == "objective":
                objective((r.weight, gram.cost))
            else:
                nl.add_g(1.0 - gram.cost / r.bound**2, 0.0, np.inf)
        self._elim = None
        if not elim_channels:
            return None
        self._elim = EliminatedH2(elim_channels, theta)
        self._elim_cb = H2Callback("h2", self._elim)
        return self._elim_terms(s.n_params, has_tau)

    def _add_hinf_grid(self, nl: NLPLayout, objective) -> list:
        """H-infinity requirements on the frequency grid (lifted controller responses, one
        mapped slot function); returns the grid blocks ``(block, data offset, level offset,
        level-scale offset, bound)``."""
        problem, opts, s = self.problem, self.problem.options, self.structure
        self.grid = frequency_grid(problem)
        n_hinf = sum(1 for r in problem.requirements if r.kind == "hinf")
        # the guard's refinement slots: only where it checks exact norms (H-inf objectives)
        n_hobj = any(r.kind == "hinf" and r.role == "objective" for r in problem.requirements)
        # reserved slots: 5 per refinement round, 3 per local peak (4 at most) per restart
        # and 3 per missed peak (2 at most) per round continued by the guard
        n_extra = (
            max(opts.adaptive_rounds, 0) * 5
            + max(opts.restarts, 0) * 12
            + (max(opts.guard_rounds, 0) * 6 if opts.stability_guard and n_hobj else 0)
        ) * n_hinf
        self.n_base = self.grid.size
        self.nslots = self.n_base + n_extra
        self.omega_par = ca.SX.sym("omega", self.nslots)
        self._hinf: list[tuple[Requirement, HinfBlock, ca.SX | None]] = []
        self._lift_off = None
        hinf_reqs = [r for r in problem.requirements if r.kind == "hinf"]
        grid_specs: list = []
        if not hinf_reqs:
            return grid_specs
        omega_off = nl.add_p(self.omega_par)
        for r in hinf_reqs:
            blk = HinfBlock(r, weighted_channel_plant(problem.plant, r), self.nslots)
            data_off = nl.add_p(blk.par)
            gvar = None
            g_off = gsc_off = None
            if r.role == "objective":
                gvar = ca.SX.sym(f"g_{r.name}")
                gsc = ca.SX.sym(f"gscale_{r.name}")
                gsc_off = nl.add_p(gsc)
                g_off = nl.add_x(gvar, 0.0, np.inf)
                objective((r.weight, gvar * gsc))
            self._hinf.append((r, blk, gvar))
            grid_specs.append((blk, data_off, g_off, gsc_off, r.bound))
        # lifted controller responses X_k = (j w_k I - Ak)^-1 Bk, one block per slot
        nlift = 2 * s.order * s.ny if opts.hinf_lift else 0
        self._lift_off = nl.x_off()
        self._nlift = nlift
        if nlift:
            nl.add_x(ca.SX.sym("X", nlift * self.nslots), -np.inf, np.inf)
        rs_off = nl.add_p(ca.SX.sym("rs", self.nslots))
        fslot, dslot = self._slot_function([g[0] for g in grid_specs])
        fmaps, dmaps = {}, {}
        for N in {self.nslots, self.n_base}:
            fmaps[N] = fslot.map(N)
            dmaps[N] = {k: (f.map(N), r, c) for k, (f, r, c) in dslot.items()}
        call = GridCall(
            fmaps,
            dmaps,
            self.nslots,
            s.n_params,
            omega_off,
            self._lift_off,
            nlift,
            grid_specs,
            opts.hinf_rtol,
            rs_off,
        )
        n_res = nlift * self.nslots
        n_con = sum(g[0].m for g in grid_specs) * self.nslots
        lo = np.concatenate([np.zeros(n_res), np.zeros(n_con)])
        hi = np.concatenate([np.zeros(n_res), np.full(n_con, np.inf)])
        nl.mx_terms.append((call, lo, hi))
        return grid_specs

    def _add_tracks(self, nl: NLPLayout, grid_specs: list) -> None:
        """Tracked exact peaks of the SISO H-infinity channels (a local reduction of
        ``max_w |G(jw)|^2 <= level`` around each of ``track_peaks`` peaks)."""
        opts, s = self.problem.options, self.structure
        self._tracks: list[PeakTrack] = []
        nt = opts.track_peaks
        for blk, _data_off, g_off, gsc_off, bound in grid_specs if nt else []:
            if blk.m != 1:
                continue
            modal = ModalResponse(blk.wp)
            if not modal.ok:
                continue
            fn, dfn = self._track_function(modal)
            dmap = {k: (f.map(nt), r, c) for k, (f, r, c) in dfn.items()}
            tr = PeakTrack(
                blk.req, fn.map(nt), dmap, nt, nl.x_off(), nl.p_off(), -1, g_off, gsc_off, bound
            )
            nl.add_x(ca.SX.sym(f"r_{blk.req.name}", nt), 1.0, 1.0)
            nl.add_p(ca.SX.sym(f"wref_{blk.req.name}", nt))
            tr.rtol = opts.hinf_rtol
            tr.n_theta = s.n_params
            nl.mx_terms.append((tr, np.full(3 * nt, -np.inf), np.full(3 * nt, np.inf)))
            self._tracks.append(tr)

    def _add_controller_certificate(self, nl: NLPLayout, Ak: ca.SX) -> None:
        """The controller's stability certificate where its structure does not reduce
        stability to bounds: ``(Ak + a I) L L' + L L' (Ak + a I)' + I = 0``."""
        problem, opts, s = self.problem, self.problem.options, self.structure
        self._cert = None
        if not s.needs_lyapunov_certificate(problem.controller_stable):
            return
        n = s.order
        ltri = [(i, j) for i in range(n) for j in range(i + 1)]
        lv = ca.SX.sym("L", len(ltri))
        ls = ca.SX.sym("Lscale", len(ltri))
        lq = ca.SX.sym("Lq", len(ltri))
        L = ca.SX(n, n)
        for k, (i, j) in enumerate(ltri):
            L[i, j] = lv[k] * ls[k]
        Q = ca.mtimes(L, L.T)
        As = Ak + opts.controller_margin * ca.SX.eye(n)
        R = ca.mtimes(As, Q) + ca.mtimes(Q, As.T) + ca.SX.eye(n)
        res = ca.vertcat(*[R[i, j] for (i, j) in ltri]) / lq
        lo = np.full(len(ltri), -np.inf)
        lo[[k for k, (i, j) in enumerate(ltri) if i == j]] = 1e-12
        nl.add_x(lv, lo, np.inf)
        nl.add_p(ls, lq)
        nl.add_g(res, 0.0, 0.0)
        self._cert = (ltri, len(ltri))

    def _add_pole_disk(self, nl: NLPLayout, Ak: ca.SX, disk: bool) -> None:
        """The controller's poles in the disk ``|s| <= rho``: ``rho^2 Q - Ak Q Ak' = M M'``
        with ``Q = I + L L'`` (a closed feasible set: the bound itself is attainable)."""
        self._disk = None
        if not disk:
            return
        n = self.structure.order
        ltri = [(i, j) for i in range(n) for j in range(i + 1)]
        rho = float(self.max_frequency)
        lv = ca.SX.sym("Ld", len(ltri))
        mv = ca.SX.sym("Md", len(ltri))
        L, M = ca.SX(n, n), ca.SX(n, n)
        for k, (i, j) in enumerate(ltri):
            L[i, j] = lv[k]
            M[i, j] = mv[k]
        Q = ca.SX.eye(n) + ca.mtimes(L, L.T)
        R = rho**2 * Q - ca.mtimes(ca.mtimes(Ak, Q), Ak.T) - ca.mtimes(M, M.T)
        nl.add_x(lv, -np.inf, np.inf)
        nl.add_x(mv, -np.inf, np.inf)
        nl.add_g(ca.vertcat(*[R[i, j] for (i, j) in ltri]) / rho**2, 0.0, 0.0)
        self._disk = (ltri, rho)

    def _add_regions(self, nl: NLPLayout, Ak: ca.SX, Acl: ca.SX) -> None:
        """Pole-region requirements (:mod:`.regions`): one certificate per region, on the
        controller's ``Ak`` or on the closed loop's ``Acl``."""
        problem = self.problem
        self._regions: list[tuple[PoleRequirement, RegionCertificate | PolynomialRegion]] = []
        if not problem.pole_requirements:
            return
        A = problem.plant.A
        scale = float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 1.0
        scale = max(scale, 1e-6)
        for req in problem.pole_requirements:
            M = Ak if req.kind == "controller_poles" else Acl
            for cert in certificates(req, ca.densify(M), scale):
                nl.add_x(cert.unknowns, -np.inf, np.inf)
                nl.add_p(cert.params)
                nl.add_g(cert.residual, cert.lower, cert.upper)
                self._regions.append((req, cert))

    def _add_guard(self, Ak: ca.SX, Acl: ca.SX) -> None:
        """The stability guard (:mod:`.guard`): the objective is NaN at controllers that do
        not stabilize the loop with the margins, so that IPOPT's line search stays in the
        stabilizing set."""
        opts = self.problem.options
        self._guard = None
        if not opts.stability_guard:
            return
        acl = ca.Function("acl", [self.theta], [Acl, ca.densify(Ak)])
        # the controller's own stability is a constraint of the NLP (bounds or a Lyapunov
        # certificate), which IPOPT may violate on its way: the guard leaves it to them (on
        # the paper's Fb6z problem, guarding it too sent a start to a worse optimum)
        cm = None
        norms = [self._exact_norm(r) for r, _b, g in self._hinf if g is not None]
        self._guard = StabilityGuard(
            "guard", acl, opts.stability_margin, cm, norms, opts.guard_gap_factor
        )

    def _exact_norm(self, r: Requirement):
        """``theta -> (exact norm, peak frequency)`` of requirement ``r``."""
        problem = self.problem

        def norm(theta: np.ndarray) -> tuple[float, float]:
            return requirement_norm(problem, r, self.controller(theta))

        return norm

    def _guard_input(self, xv: ca.MX, pm: ca.MX) -> ca.MX:
        """The guard's input at the NLP point: theta and the squared level of each gridded
        H-infinity objective (its epigraph unknown times its scale)."""
        parts = [xv[: self.structure.n_params]]
        for _blk, _d, g_off, gsc_off, _bound in self._grid_specs:
            if g_off is not None:
                parts.append(xv[g_off] * pm[gsc_off])
        return ca.vertcat(*parts)

    def _finish(self, nl: NLPLayout, f: ca.SX, mx_terms_h2) -> None:
        """The compact graph (the SX part as one function, each grid block a mapped
        function), the NLP's bounds and IPOPT's options; builds the base solver."""
        opts = self.problem.options
        x = ca.vertcat(*nl.x_parts)
        p = ca.vertcat(*nl.p_parts)
        g = ca.vertcat(*nl.g_parts) if nl.g_parts else ca.SX(0, 1)
        self.lbx, self.ubx = np.concatenate(nl.lbx_parts), np.concatenate(nl.ubx_parts)
        fsx = ca.Function("core", [x, p], [f, g])
        xm = ca.MX.sym("x", x.numel())
        pm = ca.MX.sym("p", p.numel())
        lbg, ubg, mx_terms = nl.lbg, nl.ubg, nl.mx_terms

        def assemble(xv: ca.MX, tracks: bool, record: bool = False, pieces: list | None = None):
            """Objective and constraints at ``xv`` (the tracked-peak terms when asked);
            ``record``: the layout of the full NLP (offsets of the MX terms are kept);
            ``pieces``: filled with (mapped term or None, its rows) in the order of g."""
            fv, gv = fsx(xv, pm)
            if self._guard is not None:
                fv = fv + self._guard(self._guard_input(xv, pm))
            gl, lo_l, hi_l = [gv], list(lbg), list(ubg)
            parts: list = [(None, gv)]
            if mx_terms_h2 is not None:
                gcall, glo, ghi, fcall = mx_terms_h2
                ge = gcall(xv, pm)
                if ge.numel():
                    gl.append(ge)
                    parts.append((None, ge))
                    lo_l.append(glo)
                    hi_l.append(ghi)
                fv = fv + fcall(xv, pm)
            for call, lo, hi in mx_terms:
                if isinstance(call, PeakTrack) and not tracks:
                    continue
                if record:
                    call.g_off = int(sum(v.size for v in lo_l))
                gl.append(call(xv, pm))
                parts.append((call, gl[-1]))
                lo_l.append(lo)
                hi_l.append(hi)
            if pieces is not None:
                pieces += parts
            return fv, ca.vertcat(*gl), lo_l, hi_l

        self._assemble = assemble
        self._grid_call = next((c for c, _, _ in mx_terms if isinstance(c, GridCall)), None)
        full_pieces: list = []
        fm, gm, lbg_all, ubg_all = assemble(xm, True, record=True, pieces=full_pieces)
        self.nx, self.np_, self.ng = x.numel(), p.numel(), gm.numel()
        self.lbg = np.concatenate(lbg_all) if lbg_all else np.zeros(0)
        self.ubg = np.concatenate(ubg_all) if ubg_all else np.zeros(0)
        ipopt = {
            "ipopt.print_level": opts.print_level,
            "ipopt.sb": "yes",
            "print_time": False,
            "show_eval_warnings": False,
            "ipopt.tol": opts.tol,
            "ipopt.max_iter": opts.max_iter,
            "ipopt.max_wall_time": float(opts.max_wall_time_s),
            "ipopt.mu_strategy": "adaptive",
            "ipopt.hessian_approximation": opts.hessian,
            "ipopt.bound_relax_factor": 0.0,
            # stop in flat valleys (gains drifting with no real gain in the norms), as
            # systune stops on a relative objective change
            "ipopt.acceptable_tol": opts.acceptable_tol,
            "ipopt.acceptable_iter": 10,
            "ipopt.acceptable_obj_change_tol": opts.acceptable_obj_change,
        }
        ipopt.update({f"ipopt.{k}": v for k, v in opts.ipopt.items()})
        self.nlp = {"x": xm, "p": pm, "f": fm, "g": gm}
        self._variants: dict = {}
        # per variant: (x of the full NLP as an expression of its unknowns, its g pieces)
        self._variant_x: dict = {(True, True): (xm, full_pieces)}
        self._derivs: dict = {}
        self._ipopt_opts = ipopt
        self._solvers: dict = {}
        self.solver = self._get_solver(False, cold=True, full=False)[0]

    # ------------------------------------------------------------------ helpers
    def _elim_terms(self, n_theta: int, has_tau: bool):
        """MX constraints/objective of the eliminated H2 requirements."""
        reqs = self._elim_reqs
        cb = self._elim_cb
        obj_idx = [i for i, r in enumerate(reqs) if r.role == "objective"]

        def gcall(x, p):
            J = cb(x[:n_theta])
            t_scale = p[0]
            out = []
            for i, r in enumerate(reqs):
                if r.role == "objective":
                    if has_tau:
                        out.append(x[n_theta] - r.weight**2 * J[i] / t_scale)
                else:
                    out.append(1.0 - J[i] / r.bound**2)
            return ca.vertcat(*out) if out else ca.MX(0, 1)

        def fcall(x, p):
            if has_tau or not obj_idx:
                return ca.MX(0)
            J = cb(x[:n_theta])
            return sum(reqs[i].weight * J[i] for i in obj_idx) / p[0]

        n_g = sum(1 for r in reqs if r.role == "constraint" or has_tau)
        return gcall, np.zeros(n_g), np.full(n_g, np.inf), fcall

    def _slot_function(self, blocks: list[HinfBlock]) -> tuple[ca.Function, dict]:
        """At one grid point: residual of the lifted response (j w I - Ak) X - Bk and, for
        each H-infinity requirement, e_k(level I - H)/norm_by >= 0 with K = Ck X + Dk; with
        its derivative functions (see :func:`local_derivatives`)."""
        st = self.structure
        n, ny = st.order, st.ny
        th = ca.SX.sym("th", st.n_params)
        lifted = self.problem.options.hinf_lift
        lift = ca.SX.sym("X", 2 * n * ny if lifted else 0)
        w = ca.SX.sym("w")
        d = ca.SX.sym("d", sum(b.per_slot for b in blocks))
        lev = ca.SX.sym("lev", len(blocks))
        nb = ca.SX.sym("nb", len(blocks))
        rs = ca.SX.sym("rs")
        Ak, Bk, Ck, Dk = st.matrices(th)
        if n and not lifted:
            res = ca.SX(0, 1)
            Kjw = controller_response_sx(Ak, Bk, Ck, Dk, w)
        elif n:
            X = CMat(ca.reshape(lift[: n * ny], n, ny), ca.reshape(lift[n * ny :], n, ny))
            R = CMat(-Ak, ca.SX.eye(n) * w) @ X - CMat(Bk)
            res = ca.vertcat(ca.vec(R.re), ca.vec(R.im)) * rs
            Kjw = CMat(Ck) @ X + CMat(Dk)
        else:
            res = ca.SX(0, 1)
            Kjw = CMat(Dk)
        cons = []
        off = 0
        for i, blk in enumerate(blocks):
            H = blk.hermitian_from(d[off : off + blk.per_slot], Kjw)
            off += blk.per_slot
            M = CMat.eye(blk.m).scale(lev[i]) - H
            cons += hermitian_entries(M.scale(1.0 / nb[i]), blk.m)
        cons = ca.vertcat(*cons)
        ins = [th, lift, w, d, lev, nb, rs]
        derivs = local_derivatives("slot", ins, [th, lift, lev], [res, cons])
        return ca.Function("slot", ins, [res, cons]), derivs

    def _track_function(self, modal: ModalResponse) -> tuple[ca.Function, dict]:
        """One tracked peak: (theta, r, w_ref, level, norm) -> [(level - f)/norm,
        df/dr/norm, d2f/dr2/norm] with f = sigma_max(G(j w_ref r))^2 (one-column/row G);
        with its derivative functions (see :func:`local_derivatives`)."""
        st = self.structure
        th = ca.SX.sym("th", st.n_params)
        r = ca.SX.sym("r")
        wref = ca.SX.sym("wref")
        lev = ca.SX.sym("lev")
        nb = ca.SX.sym("nb")
        w = wref * r
        Kjw = controller_response_sx(*st.matrices(th), w)
        G = lft_response_sx(*modal.sx_blocks(w), Kjw)
        f = ca.sumsqr(G.re) + ca.sumsqr(G.im)
        df = ca.jacobian(f, r)
        ddf = ca.jacobian(df, r)
        out = ca.vertcat((lev - f) / nb, df / nb, ddf / nb)
        ins = [th, r, wref, lev, nb]
        derivs = local_derivatives("peak", ins, [th, r, lev], [out])
        return ca.Function("peak", ins, [out]), derivs

    @staticmethod
    def _check_feedthrough(r: Requirement, D: ca.SX, theta: ca.SX) -> None:
        if D.numel() == 0:
            return
        f = ca.Function("D", [theta], [ca.densify(D)])
        if not ca.depends_on(D, theta):
            val = np.array(f(np.zeros(theta.numel())))
            if np.any(val != 0):
                raise SolveError(
                    f"the H2 norm of {r.name} is infinite: the closed-loop channel has a "
                    f"feedthrough D = {val.ravel()[:4]} that no controller of this structure "
                    "can remove (use a strictly proper plant channel or an H-infinity goal)"
                )

    def controller(self, theta: np.ndarray) -> control.StateSpace:
        Ak, Bk, Ck, Dk = (np.array(m) for m in self._kfun(theta))
        return control.ss(Ak, Bk, Ck, Dk)

    # ------------------------------------------------------------------ initial points
    def _max_frequency(self) -> float | None:
        """Bound on the controller's pole magnitudes (rad/s) of the solver option
        ``controller_max_frequency``, None when not asked for."""
        mf = self.problem.options.controller_max_frequency
        return None if mf is None or mf <= 0 else float(mf)

    def _pole_limit(self) -> float | None:
        """The tightest bound on the controller's pole magnitudes (rad/s): the solver option
        or a ``controller_poles`` requirement's ``max_frequency``; None without one."""
        bounds = [
            float(r.max_frequency)
            for r in self.problem.pole_requirements
            if r.kind == "controller_poles" and r.max_frequency is not None
        ]
        mf = self._max_frequency()
        if mf is not None:
            bounds.append(mf)
        return min(bounds) if bounds else None

    #: a stalled solve whose controller has a pole faster than this many times the upper
    #: edge of the plant's band is diagnosed as running away (see :meth:`_runaway`)
    RUNAWAY_FACTOR = 10.0

    def _verified_iterate(self, kx: np.ndarray | None):
        """Mid-solve test ``x -> bool`` (x: the variant's unknowns, ``kx`` their indices in
        the full NLP, None: all): the iterate's controller passes the exact verification."""
        npar = self.structure.n_params
        # the controller parameters are the NLP's first unknowns and no variant drops them
        idx = np.arange(npar) if kx is None else np.flatnonzero(np.asarray(kx) < npar)

        def test(x: np.ndarray) -> bool:
            # verify checks closed-loop (and controller) stability itself, with the margin
            return verify(self.problem, self.controller(x[idx])).verified

        return test

    def _grid_gap(self, ver: Verification) -> bool:
        """The iterate of ``ver`` exploits a gap of the frequency grid: an exact H-infinity
        constraint norm above ``GAP_FACTOR`` times its bound (a lightly damped closed-loop
        resonance between grid points; measured on Fb4z's run-away starts: ||0.5 S|| =
        103-196 against 1, where a tracked polish from the iterate diverges)."""
        return any(
            ver.norms.get(r.name, 0.0) > GAP_FACTOR * r.bound
            for r, _b, _g in self._hinf
            if r.role == "constraint" and r.bound is not None
        )

    def _runaway_theta(self, x: np.ndarray) -> bool:
        """Mid-solve test of the watch: the controller of iterate ``x`` has run away."""
        K = self.controller(x[: self.structure.n_params])
        return self._runaway(K) is not None

    def _runaway(self, K: control.StateSpace) -> str | None:
        """Diagnosis of a stalled solve whose controller poles run away: the objective's
        infimum is then approached with an unbounded controller pole (a strictly proper
        structure approximating a feedthrough, or a pole-zero pair drifting off), there is
        no attained optimum and IPOPT creeps along the valley. None if the controller's
        spectral radius is within ``RUNAWAY_FACTOR`` times the plant band (rad/s)."""
        Ak = np.asarray(K.A)
        if Ak.size == 0:
            return None
        rho = float(np.max(np.abs(np.linalg.eigvals(Ak))))
        lim = self.RUNAWAY_FACTOR * self.plant_band()[1]
        mf = self._pole_limit()
        if rho <= lim or (mf is not None and rho <= mf * (1 + self.problem.options.hinf_rtol)):
            return None  # within the band, or held by a bound that the solve converges onto
        return (
            f"controller pole magnitude {rho:.3g} rad/s > {self.RUNAWAY_FACTOR:g} x the plant "
            f"band ({self.plant_band()[1]:.3g} rad/s): the optimum is approached with an "
            "unbounded controller pole (a strictly proper controller approximating a "
            'feedthrough?); bound it with a [[requirement]] of kind "controller_poles" and '
            "max_frequency"
        )

    def plant_band(self) -> tuple[float, float]:
        """Frequency band (rad/s) of the plant's resonant poles (damping ratio < 0.7; all
        poles if none), from which random initial controller poles are drawn."""
        if getattr(self, "_band", None) is None:
            self._band = self._plant_band()
        return self._band

    def _plant_band(self) -> tuple[float, float]:
        return resonant_band(self.problem.plant.A)

    def _gain_scale(self) -> float:
        p = self.problem.plant
        grid = frequency_grid(self.problem, 60)
        blk = p.frequency_blocks(grid)
        n22 = np.max(np.linalg.norm(blk["P22"], ord=2, axis=(1, 2)))
        n11 = np.max(np.linalg.norm(blk["P11"], ord=2, axis=(1, 2)))
        n12 = np.max(np.linalg.norm(blk["P12"], ord=2, axis=(1, 2)))
        n21 = np.max(np.linalg.norm(blk["P21"], ord=2, axis=(1, 2)))
        cands = []
        if n22 > 0:
            cands.append(0.3 / n22)
        if n12 > 0 and n21 > 0 and n11 > 0:
            cands.append(0.3 * n11 / (n12 * n21))
        return float(min(cands)) if cands else 1.0

    def initial_point(self, k: int, seed: int = 0) -> np.ndarray:
        """Start ``k`` of a seeded batch: a random stable controller that stabilizes the
        loop (and is stable if required), of the gain scale of
        ``SolverOptions.start_gain_decades``. Deterministic in (k, seed)."""
        rng = np.random.default_rng([seed, k])
        band = self.plant_band()
        gain = self._gain_scale()
        s = self.structure
        decades = self.problem.options.start_gain_decades
        if decades > 0:  # a gain scale of its own stream: the default starts are unchanged
            up = 10.0 ** np.random.default_rng([seed, k, 1]).uniform(0.0, decades)
            theta = s.random_params(rng, band, gain * up)
            return theta if self._acceptable(theta) else self.stabilize(theta, rng, k)
        first = None
        for _ in range(60):
            theta = s.random_params(rng, band, gain)
            if self._acceptable(theta):
                return theta
            first = theta if first is None else first
            gain *= 0.7
        return self.stabilize(first, rng, k)

    def stabilize(self, theta: np.ndarray, rng: np.random.Generator, k: int = 0) -> np.ndarray:
        """The stabilization phase (:mod:`.stabilize`): from ``theta``, a controller of the
        problem's structure that stabilizes the loop (and is stable if required), by
        minimizing the closed-loop spectral abscissa. Raises :class:`SolveError` naming the
        best spectral abscissa reached when none is found."""
        opts, s = self.problem.options, self.structure
        st = Stabilizer(
            self.problem.plant,
            s,
            min_decay=opts.stability_margin,
            controller_stable=self.problem.controller_stable,
            controller_margin=opts.controller_margin,
        )
        box = None
        if self.max_frequency is not None and opts.max_frequency_form != "disk":
            box = self.max_frequency
        bounds = s.bounds(self.problem.controller_stable, opts.controller_margin, box)
        # a full-order structure: an observer-based controller stabilizes any stabilizable
        # and detectable plant (then the phase again, for the controller's own stability)
        starts = [theta]
        K = observer_controller(self.problem.plant, rng, s.order)
        if K is not None and s.kind not in ("static", "pid"):
            try:
                starts.insert(0, s.params_from_ss(K))
            except StructureError:
                pass
        res = None
        for th in starts:
            if np.all(th >= bounds[0]) and np.all(th <= bounds[1]) and self._acceptable(th):
                return th
            r = st.run(th, rng, bounds=bounds)
            if r.stable and self._acceptable(r.theta):
                return r.theta
            res = r if res is None or r.phi < res.phi else res
        what = f"{s.kind} order {s.order}" if s.kind != "static" else "static"
        ctrl = (
            f", the controller's {res.controller_abscissa:.4g}"
            if res.controller_abscissa is not None
            else ""
        )
        raise SolveError(
            f"start {k}: no {what} controller stabilizing the loop was found: the best "
            f"closed-loop spectral abscissa reached is {res.abscissa:.4g}{ctrl} (needs < "
            f"{-opts.stability_margin:g}) after {res.evaluations} evaluations; the structure "
            "or order may be too small for this plant, or give initial controllers "
            "([starts].initial)"
        )

    def _acceptable(self, theta: np.ndarray) -> bool:
        """The loop of ``theta`` is stable with the margins, by the test of the verification
        (:func:`mackopt.lti.stable_poles`: poles within rounding of the axis are not stable)."""
        K = self.controller(theta)
        A = np.asarray(self.problem.plant.closed_loop(K).A)
        opts = self.problem.options
        if A.size and not stable_poles(np.linalg.eigvals(A), opts.stability_margin)[0]:
            return False
        Ak = np.asarray(K.A)
        if self.problem.controller_stable and Ak.size:
            if not stable_poles(np.linalg.eigvals(Ak), opts.controller_margin)[0]:
                return False
        return True

    # ------------------------------------------------------------------ one start
    def _variant(self, tracks: bool, full: bool) -> tuple[dict, np.ndarray | None, ...]:
        """(NLP, kept x indices, kept g rows) of a variant of the full NLP: without the
        tracked-peak slots (``tracks=False``) and/or without the reserved refinement slots
        of the grid (``full=False``). Left-out unknowns and constraints are removed, not
        freed: inactive slots as free constraints change IPOPT's path, and duplicated
        padding frequencies cost evaluations and make the constraints degenerate."""
        call = self._grid_call
        tracks = tracks and bool(self._tracks)
        full = self._is_full(full)
        key = (tracks, full)
        if key in self._variants:
            return self._variants[key]
        if tracks and full:
            self._variants[key] = (self.nlp, None, None)
            return self._variants[key]
        drop_x, drop_g = [np.zeros(0, int)], [np.zeros(0, int)]
        fill = np.zeros(self.nx)
        if not tracks:
            for t in self._tracks:
                drop_x.append(np.arange(t.x_off, t.x_off + t.n))
                drop_g.append(np.arange(t.g_off, t.g_off + 3 * t.n))
                fill[t.x_off : t.x_off + t.n] = 1.0
        if not full:
            xa, ga = call.rows(self.nslots)
            xb, gb = call.rows(self.n_base)
            drop_x.append(np.setdiff1d(xa, xb))
            drop_g.append(call.g_off + np.setdiff1d(ga, gb))
        keep_x = np.setdiff1d(np.arange(self.nx), np.concatenate(drop_x))
        keep_g = np.setdiff1d(np.arange(self.ng), np.concatenate(drop_g))
        nk = keep_x.size
        xs = ca.MX.sym("xs", nk)
        E = sp.csc_matrix((np.ones(nk), (keep_x, np.arange(nk))), shape=(self.nx, nk))
        xv = ca.mtimes(ca.DM(E), xs) + ca.DM(fill)
        pieces: list = []
        with self._slots(full):
            fs, gs, _, _ = self._assemble(xv, tracks, pieces=pieces)
        if gs.numel() != keep_g.size:
            raise AssertionError(f"NLP variant: {gs.numel()} rows, expected {keep_g.size}")
        nlp = {"x": xs, "p": self.nlp["p"], "f": fs, "g": gs}
        self._variants[key] = (nlp, keep_x, keep_g)
        self._variant_x[key] = (xv, pieces)
        return self._variants[key]

    @contextmanager
    def _slots(self, full: bool):
        """The grid call limited to the base grid while a variant without the reserved
        slots is built (``full=False``)."""
        call = self._grid_call
        if call is not None and not full:
            call.n_active = self.n_base
        try:
            yield
        finally:
            if call is not None:
                call.n_active = None

    def _derivatives(self, tracks: bool, full: bool) -> dict[str, ca.Function]:
        """``hess_lag`` (upper triangle of the Lagrangian's Hessian) and ``jac_g`` of a
        variant of the NLP.

        The grid and tracked-peak terms are mapped slot functions: CasADi's AD of the whole
        graph colours the derivatives through the controller parameters that every slot
        shares and evaluates the map once per colour (measured on the paper-size problem:
        the Hessian 27 ms of a 55 ms iteration). Here each slot's Hessian and Jacobian are
        SX functions of its own few unknowns (controller parameters, lifted response, level),
        mapped once, and the slots are summed into the NLP's pattern by constant sparse
        matrices; the rest (H2 terms, certificates) is left to CasADi.
        """
        tracks = tracks and bool(self._tracks)
        full = self._is_full(full)
        key = (tracks, full)
        if key in self._derivs:
            return self._derivs[key]
        nlp, keep_x, _keep_g = self._variant(tracks, full)
        xs, pm, fv, gv = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
        xv, pieces = self._variant_x[key]
        nxs = xs.numel()
        pos = np.full(self.nx, -1, np.int64)
        pos[np.arange(self.nx) if keep_x is None else keep_x] = np.arange(nxs)
        lam_f = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", gv.numel())
        L = lam_f * fv
        hess, jac = [], []
        off = 0
        with self._slots(full):
            for owner, expr in pieces:
                n = expr.numel()
                if isinstance(owner, (GridCall, PeakTrack)):
                    hess.append(owner.hessian(xv, pm, lam_g[off : off + n], pos, nxs))
                    jac.append(owner.jacobian(xv, pm, pos, nxs))
                else:
                    if n:
                        L = L + ca.dot(lam_g[off : off + n], expr)
                    jac.append(ca.jacobian(expr, xs))
                off += n
        H = ca.triu(ca.hessian(L, xs)[0])
        for h in hess:
            H = H + h
        self._derivs[key] = {
            "hess_lag": ca.Function("hess_l", [xs, pm, lam_f, lam_g], [H]),
            "jac_g": ca.Function("jac_g", [xs, pm], [gv, ca.vertcat(*jac)]),
        }
        return self._derivs[key]

    def _is_full(self, full: bool) -> bool:
        return full or self._grid_call is None or self.n_base == self.nslots

    def _get_solver(self, tracks: bool, cold: bool, full: bool = True):
        """(IPOPT, its divergence watch) for a variant of the NLP (see :meth:`_variant`);
        ``cold=False``: the re-solve warm-started from a primal-dual point (adaptive rounds)."""
        tracks = tracks and bool(self._tracks)
        key = (tracks, cold, self._is_full(full))
        if key not in self._solvers:
            opts = dict(self._ipopt_opts)
            if not cold:
                opts.update(
                    {
                        # a warm re-solve that converges does so in a few tens of iterations;
                        # one that stalls falls back early (see solve)
                        "ipopt.max_iter": max(1, self.problem.options.max_iter // 2),
                        "ipopt.warm_start_init_point": "yes",
                        "ipopt.warm_start_bound_push": 1e-9,
                        "ipopt.warm_start_mult_bound_push": 1e-9,
                        "ipopt.mu_init": 1e-6,
                    }
                )
            name = (
                "synth"
                + ("_tracked" if tracks else "")
                + ("" if full else "_base")
                + ("" if cold else "_warm")
            )
            nlp = self._variant(tracks, full)[0]
            if self.problem.options.slot_derivatives:
                d = self._derivatives(tracks, full)
                opts["jac_g"] = d["jac_g"]
                if self.problem.options.hessian == "exact":
                    opts["hess_lag"] = d["hess_lag"]
            cb = DivergenceWatch(
                name + "_watch",
                nlp["x"].numel(),
                nlp["g"].numel(),
                nlp["p"].numel(),
                runaway=self._runaway_theta if cold and self.problem.options.runaway_stop else None,
            )
            opts["iteration_callback"] = cb
            self._solvers[key] = (ca.nlpsol(name, "ipopt", nlp, opts), cb)
        return self._solvers[key]

    def _call(
        self, tracks: bool, cold: bool, args: dict, full: bool = True, until_verified=False
    ) -> tuple[dict, dict]:
        """Run IPOPT on the full-size point ``args`` (x0, lbx, ... in the coordinates of the
        full NLP); the solution is returned in the same coordinates. ``until_verified``:
        stop at the first iterate (every fifth) whose controller passes the exact
        verification (status ``Stopped_Verified``): the polish of a run-away stall, whose
        valley has no optimum to converge to."""
        solver, watch = self._get_solver(tracks, cold, full)
        _nlp, kx, kg = self._variant(tracks, full)
        sel = slice(None) if kg is None else kg
        watch.reset(np.asarray(args["lbg"], float)[sel], np.asarray(args["ubg"], float)[sel])
        watch.verified = self._verified_iterate(kx) if until_verified else None
        watch.deadline = self._deadline
        if kx is not None:
            a = {"p": args["p"]}
            for k in ("x0", "lbx", "ubx", "lam_x0"):
                if k in args:
                    a[k] = np.asarray(args[k], float).ravel()[kx]
            for k in ("lbg", "ubg", "lam_g0"):
                if k in args:
                    a[k] = np.asarray(args[k], float).ravel()[kg]
            sol = solver(**a)
            x = np.asarray(args["x0"], float).ravel().copy()
            x[kx] = np.array(sol["x"]).ravel()
            lam_x = np.zeros(self.nx)
            lam_x[kx] = np.array(sol["lam_x"]).ravel()
            lam_g = np.zeros(self.ng)
            lam_g[kg] = np.array(sol["lam_g"]).ravel()
            sol = {"x": x, "lam_x": lam_x, "lam_g": lam_g, "f": sol["f"]}
        else:
            sol = solver(**args)
            sol = {k: np.array(sol[k]).ravel() for k in ("x", "lam_x", "lam_g", "f")}
        st = dict(solver.stats())
        if watch.stopped:
            st["return_status"] = watch.reason
        return sol, st

    def _warm(
        self,
        theta0: np.ndarray,
        omega: np.ndarray,
        tracks: dict[str, list[float]] | None = None,
    ):
        """x0 and p for IPOPT from a controller: exact Gramians, scalings, grid data and the
        reference frequencies of the tracked peaks (rad/s, per requirement name). Sets
        ``_p_scaling``: the entries of p that scale unknowns or rows (the epigraph level,
        Gramian and certificate scalings), which a warm re-solve keeps from the solve it
        continues so that its primal-dual point stays consistent; the row scale of the
        lifted responses follows the slot frequencies and is recomputed."""
        prob = self.problem
        K = self.controller(theta0)
        x_parts = [np.asarray(theta0, float)]
        p_parts = []
        level = []
        h2vals = {}
        gram_parts = []
        for r, gram in self._h2:
            try:
                p0, s, q = gram.warm_start(theta0)
            except ValueError as exc:
                raise SolveError(str(exc)) from None
            gram_parts.append((p0, s, q))
            J0 = float(
                np.sum(
                    np.array(
                        ca.Function("J", [self.theta, gram.p, gram.s], [gram.cost])(theta0, p0, s)
                    )
                )
            )
            h2vals[r.name] = J0
            if r.role == "objective":
                level.append(r.weight**2 * J0)
        if self._elim is not None:
            Jv, _ = self._elim.evaluate(np.asarray(theta0, float))
            if not np.all(np.isfinite(Jv)):
                raise SolveError("initial controller does not stabilize the loop")
            for r, J0 in zip(self._elim_reqs, Jv, strict=True):
                h2vals[r.name] = float(J0)
                if r.role == "objective":
                    level.append(r.weight**2 * float(J0))
        hinf0 = {}
        for r, _blk, gvar in self._hinf:
            if gvar is None:
                continue
            v, _ = hinf_norm(weighted_channel_plant(prob.plant, r).closed_loop(K))
            if not np.isfinite(v):
                raise SolveError("initial controller does not stabilize the loop")
            hinf0[r.name] = v
            if gvar is not None:
                level.append(r.weight**2 * (1.02 * v) ** 2)
        t_scale = max(level) if level else 1.0
        if prob.combine == "sum":
            t_scale = sum(level) if level else 1.0
        t_scale = max(t_scale, 1e-300)
        p_parts.append(np.array([t_scale]))
        scaling = [True]  # per p part: a scaling (kept by warm re-solves) or data
        if self._tau:
            x_parts.append(np.array([1.05 * max(level) / t_scale]))
        for p0, s, q in gram_parts:
            x_parts.append(p0)
            p_parts += [s, q]
            scaling += [True, True]
        if self._hinf:
            p_parts.append(omega)
            scaling.append(False)
        for r, blk, gvar in self._hinf:
            p_parts.append(blk.slot_data(omega))
            scaling.append(False)
            if gvar is not None:
                gsc = (1.02 * hinf0[r.name]) ** 2
                p_parts.append(np.array([gsc]))
                scaling.append(True)
                x_parts.append(np.array([1.0]))
        if self._hinf:
            # residual scale of the lifted responses: 1 / (|w| + spectral size of Ak)
            Ak = np.asarray(K.A)
            size = np.max(np.abs(np.linalg.eigvals(Ak))) if Ak.size else 1.0
            p_parts.append(1.0 / (np.abs(omega) + size))
            scaling.append(False)
        if self._hinf and self._nlift:
            Ak, Bk = np.asarray(K.A), np.asarray(K.B)
            n = Ak.shape[0]
            cols = []
            for w in omega:
                X0 = np.linalg.solve(1j * w * np.eye(n) - Ak, Bk)
                cols.append(np.concatenate([X0.real.ravel(order="F"), X0.imag.ravel(order="F")]))
            x_parts.append(np.concatenate(cols))
        for tr in self._tracks:
            x_parts.append(np.ones(tr.n))
            p_parts.append(tr.wref((tracks or {}).get(tr.req.name, [])))
            scaling.append(False)
        if self._cert is not None:
            ltri, _ = self._cert
            Ak = np.asarray(K.A)
            n = Ak.shape[0]
            As = Ak + prob.options.controller_margin * np.eye(n)
            Q0 = sla.solve_continuous_lyapunov(As, -np.eye(n))
            L0 = np.linalg.cholesky((Q0 + Q0.T) / 2)
            ls = np.array([max(abs(L0[i, j]), 1e-3 * abs(L0[i, i])) for i, j in ltri])
            lq = np.ones(len(ltri))
            x_parts.append(np.array([L0[i, j] for i, j in ltri]) / ls)
            p_parts += [ls, lq]
            scaling += [True, True]
        if self._disk is not None:
            ltri, rho = self._disk
            Ak = np.asarray(K.A)
            n = Ak.shape[0]
            r0 = max(np.max(np.abs(np.linalg.eigvals(Ak))), 1e-12)
            As = Ak / max(rho, 1.05 * r0)  # outside the disk: a certificate of a larger one
            X = sla.solve_discrete_lyapunov(As, np.eye(n))
            X = (X + X.T) / 2
            Q0 = X / np.linalg.eigvalsh(X)[0]
            Lq = np.linalg.cholesky(Q0 - np.eye(n) + 1e-9 * np.eye(n))
            Rm = rho**2 * Q0 - Ak @ Q0 @ Ak.T
            ev, V = np.linalg.eigh((Rm + Rm.T) / 2)
            Mq = np.linalg.qr((V * np.sqrt(np.maximum(ev, 0.0))).T)[1].T
            x_parts.append(np.array([Lq[i, j] for i, j in ltri]))
            x_parts.append(np.array([Mq[i, j] for i, j in ltri]))
        if self._regions:
            Acl = np.asarray(prob.plant.closed_loop(K).A)
            for req, cert in self._regions:
                xv, d = cert.warm(np.asarray(K.A) if req.kind == "controller_poles" else Acl)
                x_parts.append(xv)
                p_parts.append(d)
                scaling.append(True)
        self._p_scaling = np.concatenate(
            [np.full(np.size(v), f) for v, f in zip(p_parts, scaling, strict=True)]
        )
        return np.concatenate(x_parts), np.concatenate(p_parts)

    def _bounds(self, tracks: dict[str, list[float]]) -> tuple[np.ndarray, ...]:
        """(lbx, ubx, lbg, ubg) with the tracked-peak slots of ``tracks`` switched on."""
        lbx, ubx, lbg, ubg = self.lbx.copy(), self.ubx.copy(), self.lbg.copy(), self.ubg.copy()
        for tr in self._tracks:
            a, b, c, d = tr.bounds(tracks.get(tr.req.name, []))
            lbx[tr.x_off : tr.x_off + tr.n], ubx[tr.x_off : tr.x_off + tr.n] = a, b
            lbg[tr.g_off : tr.g_off + 3 * tr.n], ubg[tr.g_off : tr.g_off + 3 * tr.n] = c, d
        return lbx, ubx, lbg, ubg

    def _seed_tracks(self, K: control.StateSpace, ver: Verification) -> dict[str, list[float]]:
        """Frequencies (rad/s) of the exact local peaks to track, per requirement: those
        within ``track_window`` of the bound (constraints) or of the norm (objectives)."""
        prob, opts = self.problem, self.problem.options
        out: dict[str, list[float]] = {}
        for tr in self._tracks:
            r = tr.req
            level = r.bound if r.role == "constraint" else ver.norms.get(r.name, np.inf)
            if not np.isfinite(level):
                continue
            cl = weighted_channel_plant(prob.plant, r).closed_loop(K)
            peaks = local_peaks(cl, self.grid, (1 - opts.track_window) * level, tr.n)
            out[r.name] = [w for w, _ in peaks if w > 0]
        return out

    def grid_slots(self, base: np.ndarray | None = None, extra=()) -> np.ndarray:
        """Frequencies (rad/s) of all grid slots: the base grid, the refinement frequencies
        ``extra``, and the unused reserved slots (left out of the NLP variants that do not
        need them; in the full NLP they repeat the last base frequency)."""
        base = self.grid if base is None else np.asarray(base, float)
        slots = off_axis_poles(self.problem, np.concatenate([base, np.asarray(list(extra), float)]))
        if slots.size < self.nslots:
            slots = np.concatenate([slots, np.full(self.nslots - slots.size, base[-1])])
        return slots

    def _with_peak_clusters(self, K: control.StateSpace, extra: list[float]) -> list[float]:
        """``extra`` plus 3-point clusters at the (at most 4) exact local peaks above half
        the bound of each H-infinity constraint at controller ``K``, within the reserved
        slots."""
        out = list(extra)
        for r, _b, _g in self._hinf:
            if r.role == "constraint":
                cl = weighted_channel_plant(self.problem.plant, r).closed_loop(K)
                for w, _v in local_peaks(cl, self.grid, 0.5 * r.bound, 4):
                    out += [v for v in peak_cluster(w)[1:4] if v not in out]
        return out[: self.nslots - self.n_base]

    def _tracked_now(self, x: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        """Frequencies (rad/s) of the tracked slots at the NLP point (x, p)."""
        return {
            tr.req.name: p[tr.p_off : tr.p_off + tr.n] * x[tr.x_off : tr.x_off + tr.n]
            for tr in self._tracks
        }

    def _guard_stuck(self, slots: np.ndarray) -> bool:
        """The guard rejected trial points of the last solve, all with their exact peaks at
        frequencies of ``slots`` (rad/s)."""
        g = self._guard
        if g is None or not g.gaps:
            return False
        return all(on_grid(w, slots) for ws in g.gaps.values() for w in ws)

    def _missed_peaks(self, known: np.ndarray) -> list[float]:
        """Grid points (rad/s) at the exact peaks that the guard found above their levels
        in the last solve, not yet on the grid: per requirement, the 2 most recent distinct
        ones, 3 points each."""
        if self._guard is None or not self._guard.gaps:
            return []
        out: list[float] = []
        for ws in self._guard.gaps.values():
            picked: list[float] = []
            for w in reversed(ws):
                if all(abs(w - v) > 1e-3 * max(w, 1e-300) for v in picked):
                    picked.append(w)
                if len(picked) == 2:
                    break
            for w in picked:
                pts = [0.0] if w == 0 else [w * (1 - 1e-3), w, w * (1 + 1e-3)]
                out += [v for v in pts if not on_grid(v, known)]
        return out

    def _reset_tracks(self, x, lam_x, lam_g) -> tuple[np.ndarray, ...]:
        """A warm-start point with the tracked slots reset (r = 1, zero multipliers)."""
        x, lam_x, lam_g = (np.array(v, float).ravel() for v in (x, lam_x, lam_g))
        for tr in self._tracks:
            x[tr.x_off : tr.x_off + tr.n] = 1.0
            lam_x[tr.x_off : tr.x_off + tr.n] = 0.0
            lam_g[tr.g_off : tr.g_off + 3 * tr.n] = 0.0
        return x, lam_x, lam_g

    def solve(
        self, theta0: np.ndarray, omega: np.ndarray | None = None, keep_initial: bool = False
    ) -> StartResult:
        """One start from ``theta0``: IPOPT, exact verification, adaptive grid.

        ``keep_initial``: ``theta0`` is a user-given controller (``[[starts.initial]]``),
        a candidate like the solves' results: when it passes the exact verification and no
        verified solve is better, the start reports it (status ``INITIAL_KEPT``, with a
        note), so that a start from a feasible design never ends worse than that design."""
        t0 = time.perf_counter()
        prob = self.problem
        opts = prob.options
        if omega is None:
            omega = self.grid
        omega = np.asarray(omega, float)
        base = omega[: self.n_base]
        extra: list[float] = []
        theta = np.asarray(theta0, float)
        history = []
        status, iters, fval = "not run", 0, float("nan")
        ver: Verification | None = None
        rounds = 0
        restarts = 0
        cold = True
        sol: dict = {}
        tracks: dict[str, list[float]] = {}
        tracking_off = False  # set when a tracked round stalled
        last_ok = None  # (theta, sol) of the last converged solve
        best = None  # (theta, verification, status) of the best verified solve
        notes: list[str] = []
        polished = False  # a run-away stall got its tracked re-solve
        polishing = False  # this solve is that re-solve: it stops once verified
        reseeded = 0  # tracked rounds continued with fresh tracks after a stall
        guarded = 0  # rounds continued with the peaks the guard found missing
        rescaled = 0  # cold re-solves from a verified iterate far below the start's level
        relax_gaps = False  # the guard no longer rejects peaks at the grid's own frequencies
        self._deadline = None if opts.max_wall_s is None else time.monotonic() + opts.max_wall_s
        ver0 = verify(prob, self.controller(theta))
        start_objective = initial_objective = ver0.objective
        if keep_initial:  # a verified user-given controller is the first candidate
            if ver0.verified:
                best = (theta.copy(), ver0, INITIAL_KEPT)
        while True:
            slots = self.grid_slots(base, extra)
            x0, p = self._warm(theta, slots, tracks)
            lbx, ubx, lbg, ubg = self._bounds(tracks)
            args = dict(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
            if not cold:
                # the scalings of the solve continued (its x and multipliers are in them)
                p = args["p"] = np.where(self._p_scaling, sol["p"], p)
                # re-solve on the refined grid, warm-started from the previous primal-dual point
                xw, lxw, lgw = self._reset_tracks(sol["x"], sol["lam_x"], sol["lam_g"])
                if self._grid_call is not None and self._nlift:
                    # lifted responses at the current controller and slot frequencies (new
                    # slots, and those left out of the previous variant)
                    li = self._grid_call.rows(self.nslots)[0]
                    xw[li] = x0[li]
                args.update(x0=xw, lam_x0=lxw, lam_g0=lgw)
            # the reserved slots join the NLP once refinement frequencies or tracks exist
            full = bool(extra) or any(tracks.values())
            if self._guard is not None:
                self._guard.reset()
                self._guard.grid = slots if relax_gaps else None
            sol, st = self._call(any(tracks.values()), cold, args, full, polishing)
            sol["p"] = p
            polishing = False
            status = st.get("return_status", "unknown")

            iters += int(st.get("iter_count", 0))
            fval = float(np.asarray(sol["f"]).ravel()[0])
            xs = np.array(sol["x"]).ravel()
            cand = xs[: self.structure.n_params]
            # keep the candidate only if it is a valid (stabilizing) controller
            if self._acceptable(cand):
                theta = cand
            ver = verify(prob, self.controller(theta))
            history.append(
                {
                    "round": rounds,
                    "restart": restarts,
                    "status": status,
                    "iterations": int(st.get("iter_count", 0)),
                    "grid": int(base.size + len(extra)),
                    "objective": ver.objective,
                    "verified": ver.verified,
                }
            )
            bad = [
                r
                for r, _b, _g in self._hinf
                if r.role == "constraint" and not ver.satisfied.get(r.name, True)
            ]
            # objectives: exact peak above the grid's value by more than rtol
            new = []
            for r in bad:
                f = ver.peak_frequency[r.name]
                if np.isfinite(f) and f >= 0:
                    new += peak_cluster(f)
            K = self.controller(theta)
            now = self._tracked_now(xs, p)
            for r, _b, _g in self._hinf:
                if r.role == "objective" and ver.closed_loop_stable:
                    f = ver.peak_frequency[r.name]
                    grid_value = grid_peak(prob, r, K, np.concatenate([slots, now.get(r.name, [])]))
                    if (
                        np.isfinite(f)
                        and f >= 0
                        and ver.norms[r.name] > grid_value * (1 + opts.hinf_rtol)
                    ):
                        new += peak_cluster(f)
            known = np.concatenate([base, extra])
            new = [w for w in new if not on_grid(w, known)]
            new = new[: self.nslots - self.n_base - len(extra)]
            converged = status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
            if ver.verified and (best is None or ver.objective < best[1].objective):
                best = (theta.copy(), ver, status)
            if self._deadline is not None and time.monotonic() > self._deadline:
                notes.append(
                    f"stopped at the start's wall-time limit (max_wall_s = {opts.max_wall_s:g} "
                    "s): its best verified iterate is reported"
                )
                break
            if (
                status.startswith("Diverged")
                and rescaled < opts.rescale_rounds
                and ver.verified
                and ver.objective < 0.5 * start_objective
                and self._runaway(K) is None
            ):
                # the objective fell by more than half during a solve that the divergence
                # watch stopped: the scalings of the solve (levels, rows, multipliers) belong
                # to the start point, and IPOPT fails on their conditioning (on COMPleib
                # AC15, order 0, a level 2e4 times below its scale and multipliers above
                # 1e7); the start goes on cold from the verified iterate with scalings of
                # its own
                rescaled += 1
                history[-1]["rescale"] = "cold re-solve from the verified iterate"
                start_objective = ver.objective
                tracks = {}
                cold = True
                continue
            missed = self._missed_peaks(np.concatenate([base, extra]))
            if not converged and not missed and not relax_gaps and self._guard_stuck(slots):
                # every point the guard rejected had its exact peak at a frequency of the
                # grid: not a gap but an infeasible iterate (lifted responses behind theta),
                # and the rejections stopped the solve; from now on the guard leaves those
                # to the solve (on the feedthrough plant with |s| <= 20: 80 rejections at
                # w = 0, then an invalid number, the same on every restart)
                relax_gaps = True
                history[-1]["guard_relaxed"] = "peaks at grid frequencies are not rejected"
            if missed and guarded < opts.guard_rounds and ver.closed_loop_stable:
                # the guard stopped steps into a gap of the grid: the missed peaks join the
                # grid and the solve goes on warm from where it was
                guarded += 1
                extra += missed[: self.nslots - self.n_base - len(extra)]
                history[-1]["guard"] = [float(w) for w in missed]
                tracks = {}
                cold = False
                continue
            runaway = None if converged else self._runaway(K)
            if converged:
                last_ok = (theta.copy(), sol)
            elif (
                any(tracks.values())
                and ver.verified
                and reseeded < opts.restarts
                and runaway is None
            ):
                # a tracked round stalled with a verified iterate, typically on its way to
                # another optimum: its tracks have gone stale (peaks moved, merged or
                # appeared), so they are seeded again from the iterate's exact response and
                # the round goes on warm from there (measured on the paper-size problem,
                # before warm re-solves kept their scalings: starts 26, 60, 74 and 77 then
                # converged, three of them to a better optimum, 1.19495 against 1.23-1.25)
                reseeded += 1
                tracks = self._seed_tracks(K, ver)
                history[-1]["reseed"] = "tracks re-seeded at the stalled, verified iterate"
                cold = False
                continue
            elif any(tracks.values()) and last_ok is not None and not tracking_off:
                # a tracked round stalled: back to the last converged point, and refine by
                # grid points only (the clusters at its peaks are already on the grid)
                tracking_off = True
                theta, sol = last_ok
                tracks = {}
                history[-1]["fallback"] = "grid refinement from the last converged point"
                cold = False
                continue
            use_tracks = bool(self._tracks) and not tracking_off
            seeds = tracks
            if use_tracks and ver.closed_loop_stable and converged and (bad or new):
                seeds = self._seed_tracks(K, ver)
            history[-1]["tracked"] = {k: [float(w) for w in v] for k, v in seeds.items() if v}
            # a run-away iterate that also exploits a gap of the grid (an exact norm far above
            # its bound: a closed-loop resonance between grid points) cannot be repaired by a
            # tracked polish from there: it is restarted like any grid-gap stall (and
            # polished once no restart is left)
            gap = (
                runaway is not None
                and restarts < opts.restarts
                and ver.closed_loop_stable
                and self._grid_gap(ver)
            )
            if runaway is not None:
                # otherwise a restart from the initial controller would run the same way
                history[-1]["diagnosis"] = runaway
                if runaway not in notes:
                    notes.append(runaway)
                if gap:
                    history[-1]["diagnosis_gap"] = "exact norm far above its bound"
                elif not polished and use_tracks and ver.closed_loop_stable and not ver.verified:
                    # one warm re-solve with the stalled iterate's exact peaks tracked, so
                    # that the start reports a verified controller of that valley
                    polished = polishing = True
                    tracks = self._seed_tracks(K, ver)
                    extra = self._with_peak_clusters(K, extra)
                    history[-1]["polish"] = "tracked warm re-solve from the stalled iterate"
                    cold = status == "Stopped_Runaway_Pole"
                    continue
            if (
                not converged
                and (runaway is None or gap)
                and restarts < opts.restarts
                and ver.closed_loop_stable
            ):
                # the solve stalled, typically while exploiting gaps of the grid: the local
                # peaks of the stalled iterate join the grid, and the start begins again
                # from its initial controller (a cold start from the stalled iterate stays
                # in the region it had reached)
                extra = self._with_peak_clusters(K, extra)
                tracks = {}
                theta = np.asarray(theta0, float)
                start_objective = initial_objective
                restarts += 1
                cold = True
                continue
            refine = bool(new) or (bool(bad) and use_tracks)
            if (
                not refine
                or not ver.closed_loop_stable
                or not converged
                or rounds == opts.adaptive_rounds
            ):
                break
            extra += new
            tracks = seeds
            rounds += 1
            # warm start (primal-dual, small barrier); measured on the paper-size problem, a
            # cold start from the converged point stalled more often (3 of 7 against 1 of 7)
            cold = False
        assert ver is not None
        theta, ver, status = reported_iterate(theta, ver, status, best)
        if status == INITIAL_KEPT:
            notes.append(
                "no verified solve improved on the given initial controller (objective "
                f"{ver.objective:.6g}): it is reported"
            )
        constraints = {
            r.name: ver.norms[r.name] for r in prob.requirements if r.role == "constraint"
        }
        # run away: diagnosed on a stalled solve, or a solve that stopped on its objective
        # change with the pole already out of the band
        final = self._runaway(self.controller(theta))
        if final is not None and final not in notes:
            notes.append(final)
        ran_away = final is not None or any("diagnosis" in h for h in history)
        return StartResult(
            theta=theta,
            controller=self.controller(theta),
            objective=ver.objective,
            constraints=constraints,
            verified=ver.verified,
            verification=ver,
            ipopt_status=status,
            iterations=iters,
            time_s=time.perf_counter() - t0,
            grid_rounds=rounds,
            grid_size=int(base.size + len(extra)),
            nlp_objective=fval,
            history=history,
            notes=notes,
            ran_away=ran_away,
        )
