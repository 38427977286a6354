"""Train a Stable-Baselines3 PPO agent to track the paper's circle, then evaluate it.

    python examples/train_ppo_circle.py [--steps 2000000] [--envs 64] [--out ppo-circle]

Needs ``pip install "bsrtrack[rl]"``.  Training: `TrackSB3VecEnv` (the compiled
vector environment) on ``paper-circle`` (the circle of Section IV-B, radius 1 m,
0.1 rad/s) with 40 s episodes starting on the path, normalized wrench actions,
PyTorch on one thread.  Evaluation: the deterministic policy over the full 150 s
scenario from the same start, seeds 0-4, e_d averaged over the final 30 s
(``ed_ss``, as `bsrtrack.simulate` reports it).  Writes ``OUT/result.json``
(budget, wall time, e_d per seed), ``OUT/learning-curve.png`` (mean episode
return and mean e_d of finished training episodes against steps) and
``OUT/policy.zip``.
"""

import argparse
import time
from pathlib import Path

import numpy as np

ON_PATH = ["initial.pose=[1.0, 0.0, 1.5707963267948966]"]
TRAIN = ["simulation.duration=40", *ON_PATH]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=2_000_000)
    p.add_argument("--envs", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="ppo-circle")
    args = p.parse_args()
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecMonitor

    from bsrtrack.gym import TrackEnv
    from bsrtrack.gym.sb3 import TrackSB3VecEnv
    from bsrtrack.io import atomic_savefig, atomic_write_json
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    class Curve(BaseCallback):
        """Mean return and final-window e_d of the episodes that ended, per rollout."""

        def __init__(self):
            super().__init__()
            self.rows, self._ret, self._ed = [], [], []

        def _on_step(self):
            for info in self.locals["infos"]:
                if "episode" in info:
                    self._ret.append(info["episode"]["r"])
                    ed = info.get("metrics", {}).get("ed_ss")
                    self._ed.append(np.nan if ed is None else ed)
            return True

        def _on_rollout_end(self):
            if self._ret:
                self.rows.append((self.num_timesteps, float(np.mean(self._ret)),
                                  float(np.nanmean(self._ed)) if np.isfinite(self._ed).any()
                                  else float("nan")))
            self._ret, self._ed = [], []

    venv = VecMonitor(TrackSB3VecEnv(args.envs, scenario="paper-circle", overrides=TRAIN))
    venv.seed(args.seed)
    model = PPO("MlpPolicy", venv, n_steps=256, batch_size=4096, n_epochs=5, gamma=0.99,
                gae_lambda=0.95, learning_rate=3e-4, ent_coef=0.0, seed=args.seed,
                policy_kwargs={"net_arch": [64, 64]}, device="cpu", verbose=0)
    curve = Curve()
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.steps, callback=curve)
    wall = time.perf_counter() - t0
    model.save(out / "policy.zip")

    eds, statuses = [], []
    for seed in range(5):
        env = TrackEnv("paper-circle", overrides=ON_PATH)
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, term, trunc, info = env.step(action)
            done = term or trunc
        eds.append(info["metrics"]["ed_ss"])
        statuses.append(info["status"])
    result = {"steps": args.steps, "envs": args.envs, "seed": args.seed,
              "wall_s": wall, "torch_threads": 1, "ed_ss_m": eds, "status": statuses,
              "ed_ss_median_m": float(np.median([np.nan if e is None else e for e in eds])),
              "curve": [{"steps": s, "return": r, "ed_ss_m": e} for s, r, e in curve.rows]}
    atomic_write_json(out / "result.json", result)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    rows = np.array(curve.rows) if curve.rows else np.zeros((0, 3))
    ax[0].plot(rows[:, 0], rows[:, 1], color="#0072B2")
    ax[0].set_ylabel("mean episode return [-]")
    ax[1].semilogy(rows[:, 0], rows[:, 2], color="#D55E00")
    ax[1].set_ylabel("training e_d, final window [m]")
    ax[1].set_xlabel("environment steps")
    fig.suptitle(f"PPO on paper-circle ({args.envs} robots, 40 s episodes)")
    fig.tight_layout()
    atomic_savefig(fig, out / "learning-curve.png", dpi=120)
    print(f"{args.steps} steps in {wall:.0f} s; evaluation e_d (150 s, final 30 s) "
          f"{[None if e is None else round(e * 1e3, 1) for e in eds]} mm, {statuses}")


if __name__ == "__main__":
    main()
