"""A trained Stable-Baselines3 policy as a controller of the comparison protocol.

A policy folder holds ``policy.zip`` (the SB3 model, ``model.save``) and
``policy.json`` (strict JSON): the algorithm, the `bsrtrack.gym.EnvOptions`
it was trained with (the action mode, action repeat, observer and look-ahead
the policy's observations depend on) and the running mean and variance of
SB3's ``VecNormalize`` that scaled its observations, with its ``clip_obs``
and ``epsilon``.  `Policy.act` applies that scaling as ``VecNormalize``
does, then SB3's deterministic ``predict``.

The policy runs in the closed loop of `bsrtrack.gym.TrackEnv`, which steps
the scenario's own plant, allocator, propellers, disturbances and camera
with the simulator's kernels (a run there equals ``simulate`` driven by the
same forces), so `policy_cell` runs one cell of the protocol
(`bsrtrack.experiments.protocol`) as the compiled controllers run it: the
cell's scenario (`protocol.base_scenario`), its per-draw overrides
(`protocol.cell_overrides`: plant factors, start pose, current) on the same
draws, each draw's seed, and the same metrics and status rule.  The
policy's episodes end only at the scenario's duration or when the robot
diverges by the simulator's rule or leaves the reference by more than
``EVAL_LOST_DISTANCE`` (then the draw is lost, as it would be in the final
window).
"""

import math
import time
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..experiments import protocol as P
from ..io import atomic_write_json, read_json

__all__ = ["Policy", "save_policy", "load_policy", "run_episodes", "policy_cell",
           "compare_cells", "render_rows", "EVAL_LOST_DISTANCE"]

POLICY_ZIP, POLICY_JSON = "policy.zip", "policy.json"
ALGORITHMS = ("SAC", "PPO")
#: [m] an evaluation episode ends (lost) this far from the reference; the protocol's
#: starts are within 1 m of it, so only a robot already far off the task stops early.
EVAL_LOST_DISTANCE = 10.0
#: `bsrtrack.gym.EnvOptions` fields that shape what the policy sees and does.
_POLICY_OPTIONS = ("action", "action_scale", "observer_bandwidth", "lookahead", "repeat")


class Policy:
    """A trained SB3 policy with the observation scaling it was trained with.

    Parameters
    ----------
    model : stable_baselines3 BaseAlgorithm
    options : dict
        `bsrtrack.gym.EnvOptions` fields of its environment (``_POLICY_OPTIONS``).
    obs_mean, obs_var : array (n_obs,)
        ``VecNormalize``'s running mean and variance of the observations.
    clip_obs, epsilon : float
        ``VecNormalize``'s clip of the scaled observations and its epsilon.
    meta : dict
        The rest of ``policy.json`` (training budget, measured e_d).
    """

    def __init__(self, model, options, obs_mean, obs_var, clip_obs, epsilon, meta=None):
        self.model = model
        self.options = dict(options)
        self.obs_mean = np.asarray(obs_mean, dtype=np.float64)
        self.obs_var = np.asarray(obs_var, dtype=np.float64)
        self.clip_obs, self.epsilon = float(clip_obs), float(epsilon)
        self.meta = dict(meta or {})

    def normalize(self, obs):
        """Observations scaled as SB3's ``VecNormalize.normalize_obs`` scales them."""
        z = (np.asarray(obs, dtype=np.float64) - self.obs_mean) / np.sqrt(
            self.obs_var + self.epsilon)
        return np.clip(z, -self.clip_obs, self.clip_obs).astype(np.float32)

    def act(self, obs):
        """Deterministic actions for a batch of observations, shape (n, n_obs)."""
        return self.model.predict(self.normalize(obs), deterministic=True)[0]


def save_policy(folder, model, vecnormalize, options, meta=None, overwrite=False):
    """Write ``policy.zip`` and ``policy.json`` into ``folder`` (created); a policy
    already there is refused unless ``overwrite``."""
    folder = Path(folder)
    if not overwrite and any((folder / n).exists() for n in (POLICY_JSON, POLICY_ZIP)):
        raise ConfigError(f"{folder} already holds a policy; choose another folder or "
                          "pass overwrite=True (--overwrite)")
    folder.mkdir(parents=True, exist_ok=True)
    algo = type(model).__name__
    if algo not in ALGORITHMS:
        raise ConfigError(f"algorithm {algo!r} is not one of {', '.join(ALGORITHMS)}")
    rms = vecnormalize.obs_rms
    model.save(folder / POLICY_ZIP)
    atomic_write_json(folder / POLICY_JSON, {
        "algorithm": algo, "options": {k: options[k] for k in _POLICY_OPTIONS},
        "obs_mean": rms.mean.tolist(), "obs_var": rms.var.tolist(),
        "clip_obs": float(vecnormalize.clip_obs), "epsilon": float(vecnormalize.epsilon),
        **(meta or {})})


def load_policy(folder):
    """The `Policy` saved in ``folder`` (a clear error naming what is missing)."""
    folder = Path(folder)
    for name in (POLICY_JSON, POLICY_ZIP):
        if not (folder / name).is_file():
            raise ConfigError(f"{folder}: no {name} (a policy folder holds {POLICY_JSON} and "
                              f"{POLICY_ZIP}, written by save_policy)")
    meta = read_json(folder / POLICY_JSON)
    algo = meta.get("algorithm")
    if algo not in ALGORITHMS:
        raise ConfigError(f"{folder / POLICY_JSON}: algorithm must be one of "
                          f"{', '.join(ALGORITHMS)}, got {algo!r}")
    keys = ("options", "obs_mean", "obs_var", "clip_obs", "epsilon")
    missing = [k for k in keys if k not in meta]
    if missing:
        raise ConfigError(f"{folder / POLICY_JSON}: no {missing[0]!r} (save_policy writes "
                          f"{', '.join(keys)})")
    from .env import env_options
    given = dict(meta["options"])
    if "lookahead" in given:
        given["lookahead"] = tuple(given["lookahead"])
    opts = env_options(**given)  # one line naming a wrong option
    import stable_baselines3
    model = getattr(stable_baselines3, algo).load(folder / POLICY_ZIP, device="cpu")
    rest = {k: v for k, v in meta.items() if k not in ("algorithm", *keys)}
    return Policy(model, {k: getattr(opts, k) for k in given}, meta["obs_mean"],
                  meta["obs_var"], meta["clip_obs"], meta["epsilon"], {"algorithm": algo, **rest})


def run_episodes(policy, scenarios, seeds, lost_distance=EVAL_LOST_DISTANCE):
    """Each scenario's whole run with the policy as its controller, from its seed.

    The robots step in lockstep so that the policy acts on all of them in one
    call.  Returns ``[(status, metrics)]`` as `bsrtrack.simulate` reports them.
    """
    from . import TrackEnv
    envs = [TrackEnv(sc, lost_distance=lost_distance, **policy.options) for sc in scenarios]
    obs = np.stack([env.reset(seed=int(s))[0] for env, s in zip(envs, seeds, strict=True)])
    out = [None] * len(envs)
    live = list(range(len(envs)))
    while live:
        act = policy.act(obs[live])
        still = []
        for j, i in enumerate(live):
            o, _, term, trunc, info = envs[i].step(act[j])
            obs[i] = o
            if term or trunc:
                out[i] = (info["status"], info["metrics"])
            else:
                still.append(i)
        live = still
    return out


def policy_cell(policy, p, traj, c, n, d):
    """One protocol cell run by the policy: ``(ed, ok, whole, None, seconds)`` of draws
    ``0 .. n-1``, the tuple `protocol._cell` returns for a compiled controller."""
    from ..controller import ADRCPlusConfig
    from ..scenario import ScenarioEditor
    from ..status import RunStatus
    t0 = time.perf_counter()
    # The scenario's controller section is not used: the policy is the controller.
    sc = P.base_scenario(p, traj, c, ADRCPlusConfig())
    idx = np.arange(n)
    over = P.cell_overrides(sc, p, c, d, idx)
    editor = ScenarioEditor(sc, over)
    scs = [editor.with_values({k: v[i] for k, v in over.items()}) for i in idx]
    runs = run_episodes(policy, scs, idx)
    status = np.array([str(RunStatus(s)) if not isinstance(s, str) else s for s, _ in runs])
    metrics = {k: np.array([np.nan if m.get(k) is None else m[k] for _, m in runs], float)
               for k in ("ed_ss", *P.WHOLE_RUN)}
    return (metrics["ed_ss"], P.completed(status), P._whole(metrics, status), None,
            time.perf_counter() - t0)


def compare_cells(policy, n, paths=("circle",), conditions=P.CONDITIONS, name="sb3",
                  others=("adrc-plus", "nmpc"), progress=None):
    """The policy and the protocol's compiled controllers ``others`` on the same cells and
    draws: ``{(controller, path, condition): distribution}`` (`protocol.distribution`) and
    the seconds each controller took."""
    every = {**P.DESIGN, **P.HELD_OUT, **P.MISSIONS}
    unknown = [p for p in paths if p not in every]
    if unknown:
        raise ConfigError(f"unknown path {unknown[0]!r}; protocol paths: {', '.join(every)}")
    d = P.draws(n)
    ctrls = {k: v for k, v in P.controllers(nmpc="nmpc" in others).items()
             if k in others and v.compiled}
    out, seconds = {}, {}
    for p in paths:
        for pp, c in P.cells({p: every[p]}):
            if c not in conditions:
                continue
            runs = {name: policy_cell(policy, pp, every[pp], c, n, d)}
            for cname, cfg in ctrls.items():
                runs[cname] = P._cell(cfg, pp, every[pp], c, n, d)
            for cname, (ed, ok, whole, _, sec) in runs.items():
                out[(cname, pp, c)] = P.distribution(ed, ok, whole["lost"], whole)
                seconds[cname] = seconds.get(cname, 0.0) + sec
            if progress:
                progress(f"  {pp}/{c}: " + ", ".join(
                    f"{k} {out[(k, pp, c)]['median'] * 1e3:.1f} mm" for k in runs))
    return out, seconds


def _mm(v):
    return "-" if v is None or not math.isfinite(v) else f"{v * 1e3:.1f}"


def render_rows(results):
    """A Markdown table of `compare_cells`' results, one row per controller and cell."""
    rows = ["| controller | path | condition | n | median e_d [mm] | p95 [mm] | max [mm] | "
            "lost | settle median [s] |", "|---|---|---|---|---|---|---|---|---|"]
    for (cname, p, c), s in sorted(results.items(), key=lambda kv: (kv[0][1], kv[0][2],
                                                                    kv[0][0])):
        settle = s.get("settle_median", float("nan"))
        rows.append(f"| {cname} | {p} | {c} | {s['n']} | {_mm(s['median'])} | "
                    f"{_mm(s['p95'])} | {_mm(s['max'])} | {s['lost']:.0%} | "
                    f"{'never' if math.isinf(settle) else f'{settle:.1f}'} |")
    return "\n".join(rows)


def main(argv=None):
    """``python -m bsrtrack.gym.sb3_policy FOLDER [--draws N] [--paths circle]
    [--out FILE]``: the policy beside ADRC+ and the compiled NMPC on the protocol's cells
    of those paths, same draws; a Markdown table (and ``--out``: strict JSON)."""
    import argparse
    import sys

    from ..errors import BsrtrackError
    ap = argparse.ArgumentParser(prog="python -m bsrtrack.gym.sb3_policy",
                                 description=main.__doc__.splitlines()[0])
    ap.add_argument("folder", help="a policy folder (policy.json and policy.zip)")
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--paths", default="circle", help="comma-separated protocol paths")
    ap.add_argument("--out", help="write the distributions as JSON here")
    args = ap.parse_args(argv)
    try:
        if args.draws < 1:
            raise ConfigError(f"--draws must be an integer >= 1, got {args.draws}")
        policy = load_policy(args.folder)
        t0 = time.perf_counter()
        res, sec = compare_cells(policy, args.draws, paths=tuple(args.paths.split(",")),
                                 progress=lambda m: print(m, file=sys.stderr))
    except BsrtrackError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(render_rows(res))
    print(f"\n{args.draws} draws per cell; seconds: " + ", ".join(
        f"{k} {v:.0f}" for k, v in sec.items()) + f"; total {time.perf_counter() - t0:.0f} s")
    if args.out:
        atomic_write_json(args.out, {"draws": args.draws, "seconds": sec, "cells": [
            {"controller": c, "path": p, "condition": k, **s} for (c, p, k), s in res.items()]})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
