"""The calibration engine: estimate the selected parameters from joint angles and
measured target poses.

Its steps (each in a module of its own):

1. **select** -- which parameters are free (:mod:`~viscal.calibrate.selection`), and which
   of them the data can determine *generically* (:mod:`~viscal.calibrate.identify`:
   Jacobians at random perturbations of the prior, not at one possibly degenerate point);
   structurally unidentifiable ones are held at their prior values and named.
2. **solve** -- the maximum a posteriori estimate (:mod:`~viscal.calibrate.problem`):
   Levenberg-Marquardt with the analytic Jacobian on the residuals
   ``r_i = P_e,i(params) - P_v,i`` (m, eye frame) plus the priors
   (:mod:`~viscal.calibrate.priors`) as extra residuals, the measurement noise
   re-estimated from the fit; a robust loss (Huber, soft-L1, Cauchy) switches to the
   trust-region reflective method. ``Options(priors=False)`` gives plain least squares,
   which holds any parameter the data determine worse than ``prior_sigma_angle`` /
   ``prior_sigma_length`` instead.
3. **reject** -- after each fit, samples whose residual distance exceeds ``reject_k``
   robust per-axis standard deviations (1.4826 x MAD of the inliers' residual components)
   are set aside and the fit repeated until the inlier set is stable. The default, 8,
   takes only gross errors (a wrong detection): on real data the tail of the residuals is
   unmodelled kinematics, not outliers (TIAGo: 11.9 mm held-out at 4.5 sigma, 11.4 mm at 8).
4. **re-select** -- identifiability is judged again around the solution, with the same
   rule; if it changed the fit is repeated.
5. **report** -- posterior standard deviations, which estimates the prior rather than the
   data decided, and the predicted held-out error (:mod:`~viscal.calibrate.crossval`).

``complete`` mode chooses among nested parameter sets by that predicted held-out error
(:mod:`~viscal.calibrate.choose`). The paper's method, Nelder-Mead on the sum of
distances with restarts, is kept as a reference solver.
"""

from __future__ import annotations

import math
import time

import numpy as np

from viscal.calibrate import identify
from viscal.calibrate.evaluate import stats
from viscal.calibrate.fitparts import fit_noise as _noise, generic_jacobians  # noqa: F401
from viscal.calibrate.fitparts import prior_sigma_vector as _sigmas
from viscal.calibrate.inputs import (check_inputs as _check_inputs, check_set_targets,
                                     orient_target as _orient_target,
                                     start_vector as _start_vector,
                                     target_indices as _target_indices,
                                     whitened_covariances as _whitening)
from viscal.calibrate.problem import (Data, Layout, Problem, all_residuals, one_blas_thread,
                                      posterior, robust_sigma, solve)
from viscal.calibrate.selection import Selection, select
from viscal.errors import CalibrationError
from viscal.kinematics.elements import ANGLE, COMPLIANCE, DISPLAY
from viscal.kinematics.model import RobotModel

from viscal.calibrate.results import (LOSSES, PRIOR_DECIDED, SOLVERS,  # noqa: F401
                                      CalibrationResult, Options, ParameterEstimate)


def _fmt_sigma(kind: str, s: float) -> str:
    """A standard deviation for a message, in display units (deg, cm, deg/(N m))."""
    scale, unit = DISPLAY[kind]
    return f"{s * scale:.3g} {unit}"


def calibrate(model: RobotModel, q: np.ndarray, measured: np.ndarray, mode: str = "full",
              selection: Selection | None = None, options: Options | None = None,
              sample_ids: np.ndarray | None = None, rotations: np.ndarray | None = None,
              sessions: np.ndarray | None = None,
              per_session: tuple[str, ...] = (),
              covariances: np.ndarray | None = None,
              targets: np.ndarray | None = None,
              start: RobotModel | np.ndarray | None = None,
              closed_form=None, velocities: np.ndarray | None = None) -> CalibrationResult:
    """Calibrate ``model`` (its values are the priors' means and the starting point) on
    configurations ``q`` (N, J) rad and measured target positions ``measured`` (N, 3) m --
    and, for a target whose full pose is measured (a model with an oriented fixture), its
    measured orientation ``rotations`` (N, 3) rotation vectors, rad, eye frame.

    ``covariances`` (N, w, w): each measurement's own covariance in the eye frame (w = 3,
    m^2, for points; w = 6 for poses, position then rotation vector, rad^2; a 6 x 6 one of
    a point measurement is cut to its position block). Each sample is then weighted by it
    (see :mod:`viscal.calibrate.problem`) instead of by one isotropic weight.

    ``targets`` (N,): which target (fixture name, or index into ``model.fixtures``) each
    sample measures, for a model with several arms (default: all the primary); the
    parameters the arms share (head, camera) are then determined by every sample.

    ``sessions`` (N,) labels each sample's session; the groups in ``per_session``
    (``target``, ``camera``) then get one set of mount parameters per session label,
    shared robot parameters otherwise.

    ``start``: where the solver starts instead (a model with the same parameters, or its
    (P,) value vector); the priors stay centred at ``model``. Started at the simulated
    truth this is the noise-limited optimum a benchmark compares with.

    ``closed_form``: the closed-form hand-eye answer of these samples
    (:func:`viscal.calibrate.closedform.estimate`) when the caller has it already (the
    gates compute it before judging the data); else it is computed here for pose
    measurements. The result keeps it (``closed_form``) for the cross-check.

    ``velocities`` (N, J) rad/s: the joint velocities at each sample's stamp (samples in
    motion); they make the camera-to-joints time offset ``time.offset`` observable
    (:mod:`viscal.calibrate.timing`)."""
    with one_blas_thread():  # small matrices: one thread is faster and leaves a core free
        return _calibrate(model, q, measured, mode, selection, options, sample_ids,
                          rotations, sessions, per_session, covariances, targets,
                          _start_vector(model, start), closed_form, velocities)


def _calibrate(model, q, measured, mode, selection, options, sample_ids, rotations, sessions,
               per_session, covariances=None, targets=None, user_start=None,
               closed_form=None, velocities=None) -> CalibrationResult:
    from viscal.calibrate import choose, sessions as sess, timing

    t0 = time.perf_counter()
    opts = options or Options()
    q, measured, rot = _check_inputs(model, q, measured, rotations)
    target = _target_indices(model, targets, len(q))
    sel = selection or select(model, mode)
    dq = None if velocities is None else np.asarray(velocities, dtype=float).reshape(q.shape)
    sel = timing.with_offset(model, sel, mode, dq)
    primary = slice(None) if target is None else target == 0
    if rot is not None and np.any(primary):
        model, sel = _orient_target(model, sel, q[primary], rot[primary])
    plan = sess.plan(model, sel, sessions, per_session, len(q))
    data = Data(q, measured, rot, opts.rotation_weight or 0.1, plan.index, target=target,
                dq=dq)
    if covariances is not None:
        data.white, data.s0 = _whitening(covariances, len(q), data.width)
        data.cov = np.asarray(covariances, dtype=float)[:, :data.width, :data.width]
    ids = np.arange(len(q)) if sample_ids is None else np.asarray(sample_ids)
    sess.check_counts(plan, ids)
    n_eq = data.width * len(q)
    if n_eq < len(sel) and mode != "complete":
        raise CalibrationError(f"{len(q)} samples give {n_eq} equations, fewer than the "
                               f"{len(sel)} parameters of a {mode} calibration")
    start, cf = user_start, closed_form
    if rot is not None and target is None and not plan.active:
        # pose measurements: the mounts start from the closed-form AX = XB answer when it
        # explains the data better than the model's own values (closedform.start_values)
        from viscal.calibrate.closedform import estimate, start_values
        cf = cf if cf is not None else estimate(model, q, measured, rot)
        if start is None and cf is not None:
            start = start_values(model, q, measured, rot, list(sel.free), cf)[0]

    def run(d, warm=None):
        x0 = start if warm is None else warm
        if mode == "complete" and opts.choose and opts.folds:
            return choose.complete(model, d, sel, opts, plan, fit, x0)
        return fit(model, d, sel, opts, plan, mode, start=x0)

    from viscal.calibrate import weighting
    weights = opts.weights if opts.rotation_weight is None else "none"
    res = weighting.choose(data, weights, run, opts.seed)
    res.closed_form = cf
    fitted = res.__dict__.pop("_fit", None)
    if fitted is not None and rot is not None and target is None and not plan.active:
        from viscal.calibrate import boardscale
        res.board_scale = boardscale.check(*fitted)
    res.sample_ids = ids
    res.rejected = [(int(ids[i]), r) for i, r in res.rejected]
    res.seconds = time.perf_counter() - t0
    return res


def _hold_sigma(model: RobotModel, name: str, opts: Options) -> float:
    """Without priors: the sigma beyond which a parameter is held at its initial value."""
    kind = model.infos[model.index[name]].kind
    if kind in (COMPLIANCE, "time"):
        from viscal.calibrate.priors import DEFAULTS
        return DEFAULTS[kind][kind]
    return opts.prior_sigma_angle if kind == ANGLE else opts.prior_sigma_length


def identifiable(model, data, layout, names, center, priority, seed=0, cached=None):
    """Generic identifiability of ``layout``'s free parameters around ``center`` (the free
    vector): kept indices and dependences (see :func:`identify.identifiable`). ``cached``:
    (names, Jacobians) of a wider layout at the same points, whose columns are taken."""
    if cached is not None:
        pos = {n: k for k, n in enumerate(cached[0])}
        cols = [pos[n] for n in layout.names]
        jacs = [j[:, cols] for j in cached[1]]
    else:
        jacs = generic_jacobians(model, data, layout, center, seed)
    return identify.identifiable(jacs, names, priority)


def fit(model: RobotModel, data: Data, sel: Selection, opts: Options, plan, mode: str,
        start: np.ndarray | None = None, generic=None,
        noise: float | None = None) -> CalibrationResult:
    """One calibration of selection ``sel`` (steps 1-5 of the module doc); ``start`` is a
    full parameter vector to start from (default: the prior); ``generic``: (names,
    Jacobians) at the prior's generic points of a layout that contains this one's;
    ``noise``: the measurement noise to assume first (default ``opts.noise_guess``)."""
    from viscal.calibrate import crossval, timing

    prior = model.values.copy()
    sigma = _sigmas(model, opts)
    full = plan.layout(model, sel, prior, sigma)
    x_start = full.prior.copy() if start is None else plan.layout(model, sel, start, sigma).prior
    priority = plan.priority(sel)
    kept, dependent = identifiable(model, data, full, full.names, full.prior, priority,
                                   opts.seed, generic)
    held = {d.name: d.reason() for d in dependent}
    if timing.NAME in held and not timing.moving(data.dq):  # say why: none taken in motion
        held[timing.NAME] = timing.reason(data.dq)
    cur = full.restrict(kept)
    n_eq = data.width * len(data.q)
    if n_eq <= len(cur):
        # even with priors: a fit that merely interpolates the samples has no noise
        # estimate, so neither the priors' weight nor any sigma would mean anything
        raise CalibrationError(f"{len(data.q)} samples give {n_eq} equations, no more than the "
                               f"{len(cur)} identifiable parameters of a {mode} calibration")
    x = x_start[kept]
    mask = np.ones(len(data.q), dtype=bool)
    state = {"rejected": {}, "message": "", "nfev": 0,
             "noise": (noise if noise and math.isfinite(noise) else opts.noise_guess)
             if opts.priors else None}
    weighted = data.rot is None or opts.rotation_weight is not None or data.white is not None
    for _ in range(3):
        x, mask, weighted = _fit_and_reject(model, data, cur, x, mask, opts, state, weighted)
        if not opts.priors:
            x, cur = _hold_weak(model, data, cur, x, mask, opts, state, held)
        # 4. identifiability again, around the solution, with the same rule: first at the
        # solution itself (one Jacobian); only if that disagrees, at its generic points
        center = full.embed(cur, x)

        def again(jac_or_none):
            if jac_or_none is None:
                k2, d2 = identifiable(model, data, full, full.names, center, priority, opts.seed + 1)
            else:
                k2, d2 = identify.identifiable(jac_or_none, full.names, priority)
            return [full.names[k] for k in k2 if full.names[k] not in held or
                    "poorly observable" not in held[full.names[k]]], d2

        names2, dep2 = again(Problem(model, full, data).jacobian(center))
        if set(names2) != set(cur.names):
            names2, dep2 = again(None)
        if set(names2) == set(cur.names):
            break
        held = {k: v for k, v in held.items() if "poorly observable" in v}
        held.update({d.name: d.reason() for d in dep2})
        cur = full.restrict([full.names.index(n) for n in names2])
        x = center[[full.names.index(n) for n in names2]]
    prob = Problem(model, cur, data, mask, state["noise"])
    res = _result(model, data, sel, full, cur, x, prob, held, state, opts, mode, plan)
    if opts.folds and len(cur):
        res.predicted = crossval.predict(prob, x, opts.folds, opts.seed, plan.active)
    res._fit = (prob, x)  # for the choice of the weighting (viscal.calibrate.weighting)
    return res


def _fit_and_reject(model, data, cur: Layout, x, mask, opts: Options, state, weighted):
    """Steps 2 and 3: solve, re-estimate the noise (MAP) and the rotation weight, reject
    gross outliers; repeated until the inlier set and the noise level are stable."""
    for _ in range(12):
        prob = Problem(model, cur, data, mask, state["noise"])
        fs = None
        if opts.loss != "linear":
            x = solve(prob, x, opts.solver, "linear", None, opts.max_nfev)
            fs = 3.0 * robust_sigma(prob.data_part(x)[0])
        x = solve(prob, x, opts.solver, opts.loss, fs, opts.max_nfev,
                  (opts.nm_restarts, opts.nm_maxfev, opts.seed))
        state["nfev"] += prob.nfev
        again = False
        if not weighted:
            # weigh rotations by the noise the first fit shows: w = sigma_pos / sigma_rot
            r_pos, r_rot = prob.all_residuals(x)
            data.w_rot = robust_sigma(r_pos[mask]) / max(robust_sigma(r_rot[mask]), 1e-6)
            weighted = again = True
        if data.weights in ("floor", "covariance+floor") and len(cur):
            from viscal.calibrate.weighting import update_floor
            r_pos, r_rot = prob.all_residuals(x)
            r = r_pos if r_rot is None else np.concatenate([r_pos, r_rot], axis=1)
            again |= update_floor(data, r, mask, len(cur))
        if state["noise"] is not None and len(cur):
            s = _noise(prob, x)
            if abs(s / state["noise"] - 1.0) > 0.1:
                again = True
            state["noise"] = s
        if opts.reject:
            new_mask, why = _inliers(*prob.all_residuals(x), mask, opts.reject_k, data)
            if new_mask.sum() < (1 - opts.max_reject_fraction) * len(data.q):
                state["message"] = (f"outlier rejection stopped: more than "
                                    f"{opts.max_reject_fraction:.0%} of the samples would be rejected")
            elif data.width * new_mask.sum() >= len(cur) and not np.array_equal(new_mask, mask):
                mask, state["rejected"], again = new_mask, why, True
        if not again:
            break
    return x, mask, weighted


def _hold_weak(model, data, cur: Layout, x, mask, opts, state, held):
    """Without priors: hold, one at a time, the parameter the data determine worse than
    its hold threshold, refitting after each."""
    while len(cur):
        prob = Problem(model, cur, data, mask, None)
        r, j = prob.data_part(x)
        cov, _, _ = posterior(j, r, cur.sigma, None)
        sig = np.sqrt(np.clip(np.diag(cov), 0, None))
        base = [n.split("@")[0] for n in cur.names]
        ratio = sig / np.array([_hold_sigma(model, n, opts) for n in base])
        worst = int(np.argmax(ratio))
        if ratio[worst] <= 1.0:
            break
        name, kind = cur.names[worst], model.infos[model.index[base[worst]]].kind
        held[name] = (f"poorly observable: sigma = {_fmt_sigma(kind, sig[worst])} from these "
                      f"data, worse than {_fmt_sigma(kind, _hold_sigma(model, base[worst], opts))}; "
                      "held at its prior value")
        keep = [k for k in range(len(cur)) if k != worst]
        cur, x = cur.restrict(keep), x[keep]
        x, mask, _ = _fit_and_reject(model, data, cur, x, mask, opts, state, True)
    return x, cur


def _inliers(r_pos: np.ndarray, r_rot: np.ndarray | None, mask: np.ndarray,
             k: float, data: Data | None = None) -> tuple[np.ndarray, dict[int, str]]:
    """Samples whose residual distance (and rotation angle) stay within ``k`` robust
    per-axis standard deviations of the current inliers', and why each other one fails.
    With measurement covariances: samples whose Mahalanobis distance stays within ``k``
    robust standard deviations of the inliers' (so a far, noisy sample is not rejected
    for an error its own covariance predicts)."""
    if data is not None and data.white is not None:
        z = data.whitened(r_pos, r_rot)
        sig = robust_sigma(z[mask])
        m = np.linalg.norm(z, axis=1)
        keep = m <= k * sig
        return keep, {int(i): f"residual {m[i]:.1f} of its own measurement sigma > {k:g} x "
                              f"robust {sig:.2f} per axis" for i in np.flatnonzero(~keep)}
    sig = robust_sigma(r_pos[mask])
    dist = np.linalg.norm(r_pos, axis=1)
    keep = dist <= k * sig
    why = {int(i): f"residual {dist[i] * 100:.2f} cm > {k:g} x robust sigma "
                   f"{sig * 100:.2f} cm per axis" for i in np.flatnonzero(~keep)}
    if r_rot is not None:
        sig_r = robust_sigma(r_rot[mask])
        ang = np.linalg.norm(r_rot, axis=1)
        bad = (ang > k * sig_r) & keep
        why.update({int(i): f"rotation residual {math.degrees(ang[i]):.2f} deg > {k:g} x "
                            f"robust sigma {math.degrees(sig_r):.2f} deg per axis"
                    for i in np.flatnonzero(bad)})
        keep &= ~bad
    return keep, why


def _result(model, data, sel, full, cur, x, prob, held, state, opts, mode, plan):
    """Step 5: the estimates with their posterior sigma and prior share, and the errors."""
    from viscal.calibrate.evaluate import stats as _stats

    mask = prob.mask
    n_p = model.n_params
    f_sig = np.full(len(full), np.nan)
    f_share = np.zeros(len(full))
    correlated: list[tuple[str, str, float]] = []
    obs = {"condition": float("nan")}
    corr_full = None
    cov = None
    if len(cur):
        r, j = prob.data_part(x)
        cov, share, _ = posterior(j, r, cur.sigma, state["noise"])
        sd = np.sqrt(np.clip(np.diag(cov), 0, None))
        pos = [full.names.index(n) for n in cur.names]
        f_sig[pos], f_share[pos] = sd, share
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov / np.outer(sd, sd)
        corr_full = (list(cur.names), np.where(np.isfinite(corr), corr, 0.0))
        iu = np.argwhere(np.triu(np.abs(corr) > 0.95, k=1))
        correlated = sorted(((cur.names[a], cur.names[b], float(corr[a, b])) for a, b in iu),
                            key=lambda t: -abs(t[2]))
        # the conditioning of what the data decide: a direction the prior holds (its share
        # above one half) is not one the data must separate
        by_data = share <= PRIOR_DECIDED
        obs = identify.observability(j[:, by_data]) if by_data.any() else obs
    xf = full.embed(cur, x)
    values = plan.final_params(full, xf)
    sessions = plan.session_values(full, xf)
    # per-parameter view on the model's names (session copies report through `sessions`)
    sig_m, share_m = np.full(n_p, np.nan), np.zeros(n_p)
    psig = full.model_sigma
    free_set = {n for n in cur.names if "@" not in n}
    copies = {n.split("@")[0] for n in cur.names if "@" in n}
    for k, n in enumerate(full.names):
        base = n.split("@")[0]
        if n in free_set or (base in copies and np.isnan(sig_m[model.index[base]])
                             and n.split("@")[1] == plan.last_label):
            sig_m[model.index[base]], share_m[model.index[base]] = f_sig[k], f_share[k]
    for t in sel.ties:
        if t.leader in free_set:
            sig_m[model.index[t.follower]] = abs(t.factor) * sig_m[model.index[t.leader]]
    tied_to = {t.follower: t.leader for t in sel.ties if t.leader in free_set}
    selected = set(sel.free) | {t.follower for t in sel.ties}
    params = []
    for i, info in enumerate(model.infos):
        n = info.name
        status = ("free" if n in free_set or n in copies else "tied" if n in tied_to
                  else "held" if n in held or n in selected else "fixed")
        params.append(ParameterEstimate(n, float(values[i]), float(model.values[i]),
                                        float(sig_m[i]), status, info.kind, info.group,
                                        tied_to.get(n), float(psig[i]), float(share_m[i])))
    for t in sel.ties:  # followers of a held leader are held with it
        if t.leader in held and t.follower not in held:
            held[t.follower] = f"tied to {t.leader}, which is held"
    calibrated = model.with_values(values)
    if sessions:
        calibrated.meta = {**calibrated.meta, "sessions": sessions}
    pos_b, rot_b = all_residuals(model, full, full.prior, data)
    pos_a, rot_a = all_residuals(model, full, xf, data)
    d_before, d_after = np.linalg.norm(pos_b, axis=1), np.linalg.norm(pos_a, axis=1)
    rotation = None
    if data.rot is not None:
        a_b, a_a = np.linalg.norm(rot_b, axis=1), np.linalg.norm(rot_a, axis=1)
        rotation = {"before": _stats(a_b), "after": _stats(a_a), "after_inliers": _stats(a_a[mask]),
                    "weight_m_per_rad": data.w_rot if data.white is None else None,
                    "angles_before": a_b, "angles_after": a_a}
    order = {n: k for k, n in enumerate(full.names)}
    unident = sorted(held.items(), key=lambda kv: order.get(kv[0], len(order)))
    return CalibrationResult(
        mode=mode, model=calibrated, initial=model, parameters=params,
        unidentifiable=unident, rejected=sorted(state["rejected"].items()), inliers=mask,
        observability=obs, correlated=correlated,
        before=stats(d_before), after=stats(d_after), after_inliers=stats(d_after[mask]),
        distances_before=d_before, distances_after=d_after,
        solver=opts.solver, loss=opts.loss, nfev=state["nfev"], seconds=0.0,
        message=state["message"], rotation=rotation,
        noise=state["noise"] if state["noise"] is not None else _noise(prob, x) if len(cur) else math.nan,
        priors=opts.priors, sessions=sessions or None, correlation=corr_full, covariance=cov,
        covariance_names=list(cur.names) if cov is not None else [])


def calibrate_set(model: RobotModel, cs, mode: str = "full", selection: Selection | None = None,
                  options: Options | None = None, per_session: tuple[str, ...] = (),
                  start: RobotModel | np.ndarray | None = None,
                  closed_form=None) -> CalibrationResult:
    """Calibrate on the valid samples of a :class:`~viscal.dataset.CalibrationSet`;
    rejected sample indices refer to the set's rows. ``per_session`` groups get a mount per
    session label of the set's ``session`` column; ``start`` as for :func:`calibrate`.
    Image-space columns (``u, v, d``; :mod:`~viscal.calibrate.imagespace`) replace the
    set's ``x, y, z`` and ``cov_*`` with the points and covariances the pixels give."""
    idx = np.flatnonzero(cs.valid)
    if idx.size == 0:
        raise CalibrationError("the calibration set has no valid sample" +
                               (f" ({cs.path})" if cs.path else ""))
    q = cs.joint_matrix(model.joint_names)[idx]
    rot = cs.rotations()
    if rot is not None and not model.fixture.oriented:
        rot = None  # a point target: the set's orientations are not used
    labels = getattr(cs, "sessions", None)
    if per_session and labels is None:
        raise CalibrationError("--per-session needs a calibration set with a 'session' column"
                               + (f" ({cs.path})" if cs.path else ""))
    from viscal.calibrate.imagespace import measurements as image_space
    image = image_space(model, cs, pose=rot is not None)  # u, v, d columns win over x, y, z
    cov = cs.covariances(6 if rot is not None else 3) if image is None else image[1][idx]
    if cov is not None and image is None:
        from viscal.covariance import fill_missing
        cov = None if np.isnan(cov[idx]).all() else fill_missing(cov[idx])
    tl = getattr(cs, "targets", None)
    check_set_targets(model, cs, idx)  # a name the model lacks: the file, line and field
    measured = cs.measured[idx] if image is None else image[0][idx]
    from viscal.calibrate.timing import set_velocities
    dq = set_velocities(cs, model.joint_names)
    return calibrate(model, q, measured, mode, selection, options, sample_ids=idx,
                     rotations=None if rot is None else rot[idx],
                     sessions=None if labels is None else np.asarray(labels)[idx],
                     per_session=per_session, covariances=cov,
                     targets=None if tl is None else np.asarray(tl, dtype=object)[idx],
                     start=start, closed_form=closed_form,
                     velocities=None if dq is None else dq[idx])
