"""Train a Stable-Baselines3 PPO agent to track the protocol's circle, then evaluate it.

    python examples/train_ppo_circle.py [--steps 800000] [--envs 16] [--out ppo-circle]
        [--eval-draws 50] [--overwrite]

Needs ``pip install "bsrtrack[rl]"``.  The task is the comparison protocol's
R = 1 m circle at 0.1 rad/s on the as-printed robot (``adrc-plus-circle``'s
plant, thrusters and disturbances; eq. 5-8 with a = 0.0275 m), starting as
the protocol starts: up to 1 m from the reference's start in any bearing,
any heading.  Training: `TrackSB3VecEnv` (the compiled vector environment),
16 robots, 60 s episodes, each action held for 5 control periods (10 Hz),
the ``"inverse"`` reward ``1 / (1 + 10 e_d + 0.3 |e_theta| + 3 |v - v_r|) -
0.05 effort`` (positive: staying on the task always pays more than getting
lost), SB3's ``VecNormalize`` of observations and rewards, starts widened
from near the path to the protocol's over the first half of the steps,
PyTorch on one thread.  Measured (docs/rl.md): 800,000 steps in 936 s on a
shared 2-core machine, median e_d 3.7 mm over 50 draws, none lost.

Evaluation: the deterministic policy over the protocol's 150 s from the
protocol's first ``--eval-draws`` drawn starts (`bsrtrack.experiments.protocol`,
cell ``circle/nominal``), e_d the mean over the final 30 s, a draw lost by the
protocol's rule (e_d above 0.15 m at any instant of the final window).

Writes into ``OUT``: ``policy.zip`` and ``policy.json`` (the policy and the
observation scaling, `bsrtrack.gym.sb3_policy`), ``result.json``
(budget, wall time, the evaluation's distribution and per-draw e_d, the
learning curve) and ``learning-curve.png``.
"""

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

#: The environment the agent trains in (`bsrtrack.gym.EnvOptions` and the scenario).
ENV = {"scenario": "adrc-plus-circle", "reward": "inverse", "reward_weights": (10.0, 0.3, 0.05),
       "velocity_weight": 3.0, "start": "drawn", "start_offset": 1.0, "start_heading": math.pi,
       "repeat": 5, "lost_distance": 3.0}
EPISODE = 60.0  # [s] training episodes (the protocol's runs are 150 s)
#: Curriculum of drawn starts: ``(offset [m], heading [rad])`` from the first to the
#: protocol's, widened linearly over the first ``RAMP`` of the steps.
FIRST_START, RAMP = (0.1, 0.2), 0.5


def train(steps, envs, seed, progress=print, episode=EPISODE):
    """PPO on `ENV` in ``episode`` s episodes: ``(model, vecnormalize, curve rows, wall
    seconds)``; a curve row is ``(steps, wall s, mean return, median e_d [m], lost)``."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from bsrtrack.gym.sb3 import TrackSB3VecEnv
    torch.set_num_threads(1)

    class Curve(BaseCallback):
        """Per rollout: mean return, median final-window e_d and fraction lost of the
        training episodes that ended in it."""

        def __init__(self):
            super().__init__()
            self.rows, self._ret, self._ed, self._lost = [], [], [], []
            self._t0 = time.perf_counter()

        def _on_rollout_start(self):
            f = min(self.num_timesteps / (RAMP * steps), 1.0)
            self.training_env.unwrapped.set_start(
                FIRST_START[0] + f * (ENV["start_offset"] - FIRST_START[0]),
                FIRST_START[1] + f * (ENV["start_heading"] - FIRST_START[1]))

        def _on_step(self):
            for info in self.locals["infos"]:
                if "episode" in info:
                    self._ret.append(info["episode"]["r"])
                    ed = info["metrics"].get("ed_ss")
                    self._ed.append(np.nan if ed is None else ed)
                    self._lost.append(info["status"] != "tracking")
            return True

        def _on_rollout_end(self):
            if not self._ret:
                return
            ed = np.asarray(self._ed, float)
            row = (self.num_timesteps, time.perf_counter() - self._t0, float(np.mean(self._ret)),
                   float(np.nanmedian(ed)) if np.isfinite(ed).any() else float("nan"),
                   float(np.mean(self._lost)))
            self.rows.append(row)
            if progress and len(self.rows) % 10 == 0:
                progress(f"  {row[0]:>9,} steps {row[1]:5.0f} s: return {row[2]:6.1f}, "
                         f"e_d {row[3] * 1e3:7.1f} mm, lost {row[4]:.0%}")
            self._ret, self._ed, self._lost = [], [], []

    overrides = [f"simulation.duration={episode}"]
    venv = VecNormalize(VecMonitor(TrackSB3VecEnv(envs, overrides=overrides, threads=1, **ENV)),
                        norm_obs=True, norm_reward=True, gamma=0.99)
    venv.seed(seed)
    venv.unwrapped.set_start(*FIRST_START)
    model = PPO("MlpPolicy", venv, n_steps=128, batch_size=256, n_epochs=10, gamma=0.99,
                gae_lambda=0.95, learning_rate=lambda f: 3e-4 * f, ent_coef=0.0,
                clip_range=0.2, seed=seed, device="cpu", verbose=0,
                policy_kwargs={"net_arch": [128, 128], "log_std_init": -1.0})
    curve = Curve()
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, callback=curve)
    return model, venv, curve.rows, time.perf_counter() - t0


def plot_curve(rows, dest, title, ramp_steps=None, window=10):
    """The learning curve: per rollout (thin) and its running mean over ``window``
    rollouts (thick; a rollout ends about three 60 s episodes)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bsrtrack.io import atomic_savefig
    r = np.array(rows, dtype=float).reshape(-1, 5)
    k = np.ones(window) / window

    def smooth(v):
        return np.convolve(v, k, mode="valid") if len(v) >= window else v

    fig, ax = plt.subplots(3, 1, figsize=(6, 6.5), sharex=True)
    x = r[:, 0]
    xs = x[window - 1:] if len(x) >= window else x
    for a, col, scale, colour, label in (
            (ax[0], 2, 1.0, "#0072B2", "mean episode return"),
            (ax[1], 3, 1e3, "#D55E00", "median e_d, final 30 s [mm]"),
            (ax[2], 4, 100.0, "#009E73", "episodes lost [%]")):
        a.plot(x, r[:, col] * scale, color=colour, lw=0.6, alpha=0.35)
        a.plot(xs, smooth(r[:, col] * scale), color=colour, lw=1.8)
        a.set_ylabel(label)
        if ramp_steps:
            a.axvline(ramp_steps, color="0.5", ls=":", lw=1)
    ax[1].set_yscale("log")
    if ramp_steps:
        ax[0].text(ramp_steps, ax[0].get_ylim()[1], " starts as the protocol's from here",
                   va="top", fontsize=8, color="0.3")
    ax[2].set_xlabel("agent steps (x 5 control periods)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    atomic_savefig(fig, dest, dpi=110)
    plt.close(fig)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=800_000)
    p.add_argument("--envs", type=int, default=16)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-draws", type=int, default=50)
    p.add_argument("--out", default="ppo-circle")
    p.add_argument("--overwrite", action="store_true", help="replace a policy in --out")
    args = p.parse_args()

    from bsrtrack.experiments import protocol as P
    from bsrtrack.gym.env import env_options
    from bsrtrack.gym.sb3_policy import load_policy, policy_cell, save_policy
    from bsrtrack.io import atomic_write_json
    out = Path(args.out)
    if not args.overwrite and (out / "policy.json").exists():
        print(f"error: {out} already holds a policy; choose another --out or pass "
              "--overwrite", file=sys.stderr)
        return 2
    print(f"training PPO for {args.steps:,} steps on {args.envs} robots")
    model, venv, rows, wall = train(args.steps, args.envs, args.seed)
    opts = env_options(**{k: v for k, v in ENV.items() if k != "scenario"})
    budget = {"algorithm": "PPO", "steps": args.steps, "periods": args.steps * opts.repeat,
              "envs": args.envs, "seed": args.seed, "wall_s": wall, "torch_threads": 1}
    save_policy(out, model, venv, vars(opts), {"training": budget}, overwrite=args.overwrite)

    n = args.eval_draws
    t0 = time.perf_counter()
    ed, ok, whole, _, _ = policy_cell(load_policy(out), "circle", P.DESIGN["circle"], "nominal",
                                      n, P.draws(n))
    dist = P.distribution(ed, ok, whole["lost"], whole)
    result = {**budget, "scenario": ENV["scenario"], "episode_s": EPISODE,
              "evaluation": {"cell": "circle/nominal", "draws": n,
                             "wall_s": time.perf_counter() - t0, **dist,
                             "ed_ss_m": [float(v) for v in ed]},
              "curve": [dict(zip(("steps", "wall_s", "return", "ed_ss_median_m", "lost"), r,
                                 strict=True)) for r in rows]}
    atomic_write_json(out / "result.json", result)
    plot_curve(rows, out / "learning-curve.png",
               f"PPO on the protocol's circle ({args.envs} robots, {EPISODE:.0f} s episodes, "
               f"drawn starts)", ramp_steps=RAMP * args.steps)
    print(f"{args.steps:,} steps in {wall:.0f} s; {n} protocol draws (circle/nominal, 150 s): "
          f"median e_d {dist['median'] * 1e3:.1f} mm, p95 {dist['p95'] * 1e3:.1f} mm, "
          f"max {dist['max'] * 1e3:.1f} mm, lost {dist['lost']:.0%}")


if __name__ == "__main__":
    sys.exit(main())
