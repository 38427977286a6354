"""``bsrtrack identify LOG... --out DIR``: estimates, their uncertainty, validation, files.

The folder holds

``identification.json``
    estimates with standard errors (white-residual and cluster-robust),
    95% intervals, correlations, the camera latency found, the noise levels,
    the solver's report, the held-out validation and (``--bootstrap N``)
    the block bootstrap's standard errors;
``scenario.toml``
    the ``--scenario`` with ``[plant]`` set to the estimates (``bsrtrack run``,
    ``serve`` and ``tune`` read it);
``tune.toml``
    a ``bsrtrack tune`` spec over that scenario whose ``[tune.randomize]``
    draws each plant parameter uniformly over its 95% interval (the
    mismatch distribution the identification leaves);
``fit.png``, ``residuals.png``
    a held-out segment simulated against the measured pose (identified and
    prior plant), and the residuals of the fit with their histograms;
``REPORT.md``, ``provenance.json``.
"""

import math
import time

import numpy as np

from ..errors import ConfigError
from . import fit as F
from . import pem as P
from .logs import check_log, read_log_file

__all__ = ["identify", "interval"]

#: z of a two-sided 95% normal interval.
Z95 = 1.959963984540054


def interval(p, se_log, z=Z95):
    """The interval ``p exp(+-z se_log)`` (normal on the log scale)."""
    return p * np.exp(-z * se_log), p * np.exp(z * se_log)


def _thrusters_of(logs, scenario, given):
    """The thrust geometry: ``--scenario``'s if given, else the logs' recorded one."""
    if given or not any(lg.scenario for lg in logs):
        return scenario.thrusters
    from ..scenario import scenario_from_dict
    rec = next(lg.scenario for lg in logs if lg.scenario)
    return scenario_from_dict({"thrusters": rec.get("thrusters", {})}).thrusters


def identify(paths, scenario, *, scenario_given=True, segment=10.0, latency=None,
             max_latency=4, holdout=5, bootstrap=0, fit_current=False, seed=0,
             figures=True, method="pem", progress=print):
    """Identify the plant from the logs at ``paths``; returns the result dict.

    Parameters
    ----------
    paths : list of str
        CSV or MCAP logs (`bsrtrack.ident.logs`).
    scenario : Scenario
        Prior plant (the fit's start), thrust geometry and bounds, and the
        base of the identified scenario.
    segment : float
        Shooting segment length [s].
    latency : int or None
        Camera latency [samples]; None: identified with the plant.
    holdout : int
        Every ``holdout``-th segment is held out for validation (0: none).
    bootstrap : int
        Block-bootstrap resamples (0: none).
    method : {"pem", "oe"}
        "pem": the output-error fit starts a prediction-error fit with the noise
        model (`bsrtrack.ident.pem`), whose estimates are reported; "oe": the
        output-error fit alone (the only one that fits a current).

    Raises
    ------
    LogError, NotIdentifiable, IdentError
    """
    if not (math.isfinite(segment) and segment > 0):
        raise ConfigError(f"--segment must be > 0 s, got {segment}")
    if method not in ("pem", "oe"):
        raise ConfigError(f"--method must be pem or oe, got {method!r}")
    if fit_current and method == "pem":
        raise ConfigError("--current is fitted by --method oe only (the prediction-error fit "
                          "has no current)")
    if holdout == 1 or holdout < 0:
        raise ConfigError(f"--holdout must be 0 (none) or >= 2, got {holdout}")
    t_start, cpu_start = time.perf_counter(), time.process_time()
    logs = [read_log_file(p) for p in paths]
    thrusters = _thrusters_of(logs, scenario, scenario_given)
    min_duration = 3 * segment
    hs = [check_log(lg, thrusters, min_duration) for lg in logs]
    h = hs[0]
    for lg, hh in zip(logs, hs, strict=True):
        if abs(hh - h) > 1e-6 * h:
            raise ConfigError(f"{lg.name} is sampled every {hh:g} s, {logs[0].name} every {h:g} s;"
                              " identify logs of one rate together")
    substeps = scenario.simulation.substeps
    p0 = scenario.plant.as_array()
    a = thrusters.a
    all_data = F.prepare(logs, h, segment, latency or 0)
    S = all_data.n_segments
    if holdout and S >= 3:
        held = np.arange(holdout - 1, S, holdout)
        if held.size == 0:
            held = np.array([S - 1])
    else:
        held = np.zeros(0, dtype=np.int64)
    keep = np.setdiff1d(np.arange(S), held)

    # The latency search and the fit see only the training segments.
    if method == "pem":
        fitres, data, lat, lat_costs, pres, pdata = _pem_training(
            logs, h, segment, p0, a, substeps, latency, max_latency, keep)
        est, se, se_w, corr = pres.p, pres.se_log_robust, pres.se_log, pres.corr
        sigma = pres.s
        solver = {"method": "extended Kalman filter prediction error: scipy.optimize."
                            "least_squares (trf) on the plant, L-BFGS-B on the noise levels",
                  "status": pres.status, "message": f"{pres.message} ({pres.rounds} plant "
                                                     "steps)", "nfev": pres.nfev,
                  "start": "output error (variable projection), nfev "
                           f"{fitres.nfev}"}
        progress(f"fit: {data.n_segments} segments of {segment:g} s, latency {lat} samples, "
                 f"{pres.nfev} filter runs, {time.perf_counter() - t_start:.1f} s")
    else:
        fitres, data, lat, lat_costs = _fit_training(logs, h, segment, p0, a, substeps, latency,
                                                    max_latency, fit_current, keep)
        pres = None
        est, se, se_w, corr = fitres.p, fitres.se_log_robust[:6], fitres.se_log[:6], fitres.corr
        sigma = fitres.sigma
        solver = {"method": "scipy.optimize.least_squares (trf, variable projection)",
                  "status": fitres.status, "message": fitres.message, "nfev": fitres.nfev}
        progress(f"fit: {data.n_segments} segments of {segment:g} s, latency {lat} samples, "
                 f"{fitres.nfev} evaluations, {time.perf_counter() - t_start:.1f} s")
    lo, hi = interval(est, se)
    result = {
        "status": "identified", "method": method, "logs": [str(p) for p in paths],
        "period": h, "segment": segment, "segments_fit": int(data.n_segments),
        "segments_held_out": int(held.size), "latency_samples": lat,
        "latency_costs": lat_costs, "sigma": sigma.tolist(), "solver": solver,
        "prior": dict(zip(F.PARAMS, p0.tolist(), strict=True)),
        "estimates": {}, "correlation": {"names": list(F.PARAMS),
                                         "matrix": np.round(corr, 4).tolist()},
        "thrusters": {"a": a, "f_min": thrusters.f_min, "f_max": thrusters.f_max},
    }
    if pres is not None:
        result["process_noise"] = pres.q.tolist()
        result["innovation_lag1_correlation"] = pres.whiteness
        result["output_error"] = {"estimates": dict(zip(F.PARAMS, fitres.p.tolist(),
                                                        strict=True)),
                                  "latency_samples": latency or 0, "rms": fitres.rms.tolist()}
    else:
        result["rms"] = fitres.rms.tolist()
    for i, name in enumerate(F.PARAMS):
        result["estimates"][name] = {
            "value": float(est[i]), "se": float(est[i] * se[i]), "rel_se": float(se[i]),
            "rel_se_white": float(se_w[i]), "ci95": [float(lo[i]), float(hi[i])]}
    if fit_current:
        result["current"] = {"value": list(fitres.current),
                             "se": np.sqrt(np.diag(fitres.cov_robust))[6:8].tolist()}
    if bootstrap:
        t0 = time.perf_counter()
        if pres is not None:
            samples, failed = P.bootstrap(pdata, keep, pres, a, substeps, n=bootstrap,
                                          seed=seed)
        else:
            samples, failed = F.bootstrap(data, fitres, a, substeps, n=bootstrap, seed=seed,
                                          fit_current=fit_current)
        if len(samples) < 2:
            raise F.IdentError(f"the bootstrap failed: {failed} of {bootstrap} refits did not "
                               "converge")
        lb = np.log(samples)
        result["bootstrap"] = {
            "resamples": bootstrap, "failed": failed, "seconds": time.perf_counter() - t0,
            "rel_se": dict(zip(F.PARAMS, np.std(lb, axis=0, ddof=1).tolist(), strict=True)),
            "ci95_percentile": {n: np.percentile(samples[:, i], [2.5, 97.5]).tolist()
                                for i, n in enumerate(F.PARAMS)}}
    if held.size:
        vdata = all_data.subset(held) if lat == (latency or 0) else F.prepare(
            logs, h, segment, lat).subset(held)
        val = F.validate(vdata, est, a, substeps, fitres.current, sigma=sigma)
        val0 = F.validate(vdata, p0, a, substeps, sigma=sigma)
        result["validation"] = {"held_out_segments": int(held.size), "warmup_s": val["warmup"],
                                "rms_xy": val["rms_xy"], "rms_psi": val["rms_psi"],
                                "prior_rms_xy": val0["rms_xy"], "prior_rms_psi": val0["rms_psi"],
                                "segments": val["segments"]}
    else:
        val = val0 = None
    result["seconds"] = time.perf_counter() - t_start
    # CPU seconds of this process (all threads): the work, whatever else shares the cores.
    result["cpu_seconds"] = time.process_time() - cpu_start
    if pres is not None:  # the figure shows the innovations the reported fit minimised
        fig_res, fig_labels = pres.residuals, _INNOVATION_LABELS
    else:
        fig_res, fig_labels = fitres.residuals, _RESIDUAL_LABELS
    result["_figures"] = (fig_res, fig_labels, data, val, val0) if figures else None
    return result


def _pem_training(logs, h, segment, p0, a, substeps, latency, max_latency, keep):
    """The output-error fit (its checks, its estimate as the start) and the prediction-error
    fit started from it, with the camera latency given or (``latency=None``) chosen by the
    prediction-error likelihood.

    The output-error fit runs once (no reweighting) at the given latency or 0.
    Without a given latency, the latency 0..``max_latency`` whose likelihood is
    largest (on the same samples for every latency) is picked with that fit's
    plant and the starting noise levels; the prediction-error fit runs there, and
    the pick is repeated with its plant and noise levels until it stays (at most
    three fits).  Returns the output-error fit, its training data, the latency,
    the costs per latency (negative log-likelihoods; None when given), the
    prediction-error fit and the data it ran on (all segments).
    """
    d = latency or 0
    data = F.prepare(logs, h, segment, d)
    oe = F.fit(data.subset(keep), p0, a, substeps, reweight=False)
    costs = None
    if latency is not None:
        pres = P.refine(data, keep, oe.p, a, substeps, oe.sigma)
    else:
        # A first pick with the output-error plant and the starting noise levels, then
        # the pick again with each prediction-error fit until it stays.
        start = P.PemResult.start(oe.p, P.Q0, oe.sigma)
        costs = P.latency_costs(logs, h, segment, keep, start, a, substeps, max_latency)
        d, pres = int(np.argmin(costs)), start
        for _ in range(3):
            data = F.prepare(logs, h, segment, d)
            pres = P.refine(data, keep, pres.p, a, substeps, pres.s, q0=pres.q)
            costs = P.latency_costs(logs, h, segment, keep, pres, a, substeps, max_latency)
            if int(np.argmin(costs)) == d:
                break
            d = int(np.argmin(costs))
    train = data.subset(keep)
    return oe, train, d, costs, pres, data


def _fit_training(logs, h, segment, p0, a, substeps, latency, max_latency, fit_current, keep):
    """`bsrtrack.ident.fit.fit` on the training segments ``keep``, with the camera latency
    given or (``latency=None``) chosen with the plant.

    Alternates: fit at a latency (0 first), then pick the latency 0..``max_latency``
    whose residuals (against the fixed noise levels `SIGMA0`, initial states
    refitted) are smallest with that fit's plant, until the pick no longer
    changes (at most three fits).  Returns the fit, its data, the latency and
    the last costs per latency.
    """
    def restrict(d):
        return d.subset(keep)
    if latency is not None:
        data = restrict(F.prepare(logs, h, segment, latency))
        return F.fit(data, p0, a, substeps, fit_current), data, latency, None
    d, tried, costs, best, start = 0, {}, None, 0, None
    for _ in range(3):
        data = restrict(F.prepare(logs, h, segment, d))
        if start is None:
            r = F.fit(data, p0, a, substeps, fit_current)
        else:  # from the last fit: its plant and noise levels, checked at the result
            r = F.fit(data, start.p, a, substeps, fit_current, sigma=start.sigma,
                      precheck=False)
        tried[d] = (r, data)
        start = r
        costs = []
        for dd in range(max_latency + 1):
            prob = F._Problem(restrict(F.prepare(logs, h, segment, dd)), a, substeps, F.SIGMA0)
            res = prob.residuals(r.p, r.current)
            costs.append(float(res @ res))
        best = int(np.argmin(costs))
        if best in tried:
            break
        d = best
    best = best if best in tried else d
    return tried[best][0], tried[best][1], best, costs


def write_outputs(folder, result, scenario, fmt="png"):
    """Write the identification folder's files into ``folder`` (a staging folder)."""
    from ..io import atomic_write_json, atomic_write_text, provenance
    identified = identified_scenario(result, scenario)
    lines = [f"{n} = {e['value']:.6g} +- {e['se']:.3g} (95%: {e['ci95'][0]:.6g} .. "
             f"{e['ci95'][1]:.6g})" for n, e in result["estimates"].items()]
    atomic_write_text(folder / "scenario.toml",
                      "# Identified by bsrtrack identify:\n" + "".join(f"#   {x}\n" for x in lines)
                      + identified.to_toml())
    from ..scenario import load_scenario
    load_scenario(folder / "scenario.toml")  # what was written reads back as a scenario
    spec = tune_spec(result, identified)
    atomic_write_text(folder / "tune.toml", spec)
    figs = result.pop("_figures", None)
    if figs is not None:
        _figures(folder, *figs, fmt=fmt)
    atomic_write_json(folder / "identification.json", result)
    atomic_write_text(folder / "REPORT.md", report(result))
    atomic_write_json(folder / "provenance.json", provenance("identify", result["status"]))
    return identified


def identified_scenario(result, scenario):
    """``scenario`` with ``[plant]`` set to the estimates of ``result`` (validated)."""
    from ..scenario import scenario_from_dict
    d = scenario.to_dict()
    d["name"] = f"identified-{scenario.name}"[:100]
    d["description"] = (f"{scenario.name} with the plant identified from "
                        f"{', '.join(result['logs'])} (bsrtrack identify)")
    d["plant"] = {n: e["value"] for n, e in result["estimates"].items()}
    d.pop("model", None)
    if d["trajectory"].get("kind") == "csv":
        from pathlib import Path
        d["trajectory"]["path"] = str(Path(d["trajectory"]["path"]).resolve())
    return scenario_from_dict(d)


def tune_table(result, identified):
    """The ``[tune]`` table of `tune_spec` (a dict): the controller's search space (when
    known), the protocol's budget and cost, and each plant parameter drawn uniformly
    over its 95% interval."""
    from ..experiments.equal_budget import SPACES, search_space
    ctype = identified.to_dict()["controller"]["type"]
    tune = {"scenarios": ["scenario.toml"], "sampler": "tpe", "trials": 48, "polish": 24,
            "batch": 4, "seed": 0, "seeds": 24, "heldout_seeds": 24}
    if ctype in SPACES:
        tune["params"] = {p.name: {"low": p.low, "high": p.high, "log": p.log}
                          for p in search_space(ctype, identified.controller)}
    tune["randomize"] = {f"plant.{n}": {"low": e["ci95"][0], "high": e["ci95"][1]}
                         for n, e in result["estimates"].items()}
    tune["cost"] = {"statistic": "mean", "metric": "ed_ss", "lost_value": 1.0, "lost": 1.0}
    return tune


def tune_spec(result, identified):
    """A ``bsrtrack tune`` spec over ``scenario.toml`` with the plant drawn uniformly
    over each parameter's 95% interval."""
    from .._toml import dumps
    from ..experiments.equal_budget import SPACES
    ctype = identified.to_dict()["controller"]["type"]
    tune = tune_table(result, identified)
    head = ("# bsrtrack tune spec written by bsrtrack identify: the controller's gains over\n"
            "# the identified plant, each parameter drawn uniformly over its 95% interval.\n"
            "#   bsrtrack tune tune.toml --out tuned\n")
    if ctype not in SPACES:
        head += (f"# No search space is known for controller {ctype!r}: add [tune.params] "
                 "before running it.\n")
    return head + dumps({"tune": tune})


def report(result):
    """REPORT.md text."""
    out = ["# Identification", "", f"Logs: {', '.join(result['logs'])}; sampled every "
           f"{result['period']:g} s; {result['segments_fit']} segments of "
           f"{result['segment']:g} s fitted, {result['segments_held_out']} held out; camera "
           f"latency {result['latency_samples']} samples; {result['seconds']:.1f} s.", "",
           "| parameter | prior | estimate | std. error | 95% interval | rel. s.e. (white) |"
           + (" bootstrap rel. s.e. |" if "bootstrap" in result else ""),
           "|---|---|---|---|---|---|" + ("---|" if "bootstrap" in result else "")]
    for n, e in result["estimates"].items():
        row = (f"| {n} | {result['prior'][n]:.4g} | {e['value']:.5g} | {e['se']:.3g} | "
               f"{e['ci95'][0]:.5g} .. {e['ci95'][1]:.5g} | {100 * e['rel_se']:.2f}% "
               f"({100 * e['rel_se_white']:.2f}%) |")
        if "bootstrap" in result:
            row += f" {100 * result['bootstrap']['rel_se'][n]:.2f}% |"
        out.append(row)
    out += ["", "Standard errors are cluster-robust over segments (sandwich); in parentheses "
            "the white-residual ones, (J^T J)^-1 s^2.", ""]
    if "validation" in result:
        v = result["validation"]
        out += [f"Held-out segments ({v['held_out_segments']}), simulated from a state fitted "
                f"on their first {v['warmup_s']:g} s: RMS position error {1000 * v['rms_xy']:.2f} "
                f"mm, heading {1000 * v['rms_psi']:.2f} mrad (prior plant: "
                f"{1000 * v['prior_rms_xy']:.2f} mm, {1000 * v['prior_rms_psi']:.2f} mrad).", ""]
    out += ["![fit](fit.png)", "", "![residuals](residuals.png)", ""]
    return "\n".join(out)


#: Figure labels and scales of the residuals: output error [mm, mrad], or normalised
#: innovations (dimensionless, unit variance when the noise model fits).
_RESIDUAL_LABELS = (("x [mm]", "y [mm]", "psi [mrad]"), 1000.0,
                    "residuals of the fit (simulated - measured)")
_INNOVATION_LABELS = (("x", "y", "psi"), 1.0,
                      "normalised innovations of the fit (measured - predicted)")


def _figures(folder, r, labels, data, val, val0, fmt="png"):
    from ..io import atomic_savefig
    from ..plots import _plt
    plt = _plt()
    if val is not None:
        # The held-out segment with the largest prior error: where the fit matters most.
        k = int(np.argmax([s["rms_xy"] for s in val0["segments"]]))
        t, sim, meas = val["traces"][k]
        _, sim0, _ = val0["traces"][k]
        fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for i, (ax, lab) in enumerate(zip(axs, ("x [m]", "y [m]", "psi [rad]"), strict=True)):
            ax.plot(t, meas[:, i], ".", ms=2, color="0.5", label="measured")
            ax.plot(t, sim[:, i], "-", color="C0", label="identified")
            ax.plot(t, sim0[:, i], "--", color="C3", label="prior")
            ax.axvline(t[0] + val["warmup"], color="0.7", lw=0.8)
            ax.set_ylabel(lab)
        axs[0].legend(loc="best", fontsize=8)
        axs[0].set_title("held-out segment: simulated from the logged forces")
        axs[-1].set_xlabel("t [s]")
        fig.tight_layout()
        atomic_savefig(fig, folder / f"fit.{fmt}", dpi=120)
        plt.close(fig)
    fig, axs = plt.subplots(3, 2, figsize=(9, 7), gridspec_kw={"width_ratios": [3, 1]})
    names, scale, title = labels
    tt = np.concatenate([data.t[i0:i0 + n] for i0, n in zip(data.starts, data.lengths,
                                                              strict=True)])
    for i, lab in enumerate(names):
        axs[i, 0].plot(tt, r[:, i] * scale, ",", color="C0")
        axs[i, 0].set_ylabel(lab)
        axs[i, 1].hist(r[:, i] * scale, bins=60, color="C0")
        axs[i, 1].set_title(f"RMS {np.sqrt(np.mean(r[:, i] ** 2)) * scale:.2f}", fontsize=8)
    axs[0, 0].set_title(title)
    axs[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    atomic_savefig(fig, folder / f"residuals.{fmt}", dpi=120)
    plt.close(fig)
