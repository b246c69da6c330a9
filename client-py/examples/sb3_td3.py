"""Stable-Baselines3's TD3 on the quick-start scenario, through uavdc.sb3.UavdcVecEnv, next to the
Rust trainer on the same scenario and budget.

    .venv/bin/python client-py/examples/sb3_td3.py [--episodes 1500] [--server target/release/env-server]

Starts an env-server (or uses --addr), trains SB3's TD3 with the trainer's quick-start settings
(configs/quickstart.toml: 5 nodes in 500 m x 500 m, 100-step episodes; 2 x 64 units, batch 64,
learning from 500 transitions, lr 1e-4, γ 0.99, τ 0.005, target noise 0.2 clipped to 0.5, policy
delay 2, Gaussian exploration σ = 0.6 decaying 0.997 per episode) on normalised actions, then
evaluates its deterministic policy on the trainer's protocol (25 episodes from seed 1000000) and,
when the trainer binary is there, trains and evaluates the Rust trainer on the same budget.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import uavdc
from uavdc.sb3 import UavdcVecEnv

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = dict(num_nodes=5, area_side=500.0, max_steps=100)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=1500, help="training episodes (the quick start's budget)")
    ap.add_argument("--server", default=str(ROOT / "target/release/env-server"))
    ap.add_argument("--addr", help="an env-server already running (host:port)")
    ap.add_argument("--trainer", default=str(ROOT / "target/release/trainer"))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    from stable_baselines3 import TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    server = None if args.addr else uavdc.LocalServer(args.server).start()
    address = args.addr or server.address
    try:
        env = UavdcVecEnv(1, address=address, normalize_actions=True, **SCENARIO)
        env.seed(1)
        noise = NormalActionNoise(mean=np.zeros(2), sigma=0.6 * np.ones(2))

        class Episodes(BaseCallback):
            """Stops after the budget; decays σ per episode as the trainer does."""

            def __init__(self):
                super().__init__()
                self.done = 0
                self.completed: list[bool] = []

            def _on_step(self) -> bool:
                for info in self.locals["infos"]:
                    if "terminal_observation" in info:
                        self.done += 1
                        self.completed.append(bool(info["metrics"]["completed"]))
                        noise._sigma = noise._sigma * 0.997
                        if self.done % 100 == 0:
                            rate = np.mean(self.completed[-100:])
                            print(f"episode {self.done}: completion over the last 100 {rate:.0%}", flush=True)
                return self.done < args.episodes

        model = TD3(
            "MlpPolicy", env, learning_rate=1e-4, buffer_size=100_000, learning_starts=500, batch_size=64,
            tau=0.005, gamma=0.99, action_noise=noise, policy_delay=2, target_policy_noise=0.2,
            target_noise_clip=0.5, policy_kwargs=dict(net_arch=[64, 64]), seed=args.seed, device="cpu",
        )
        cb = Episodes()
        started = time.monotonic()
        model.learn(total_timesteps=args.episodes * SCENARIO["max_steps"], callback=cb)
        wall = time.monotonic() - started
        env.close()

        with uavdc.Client(address) as c, c.create_group(num_lanes=25, autoreset=False, **SCENARIO) as g:
            def policy(obs):
                a, _ = model.predict(obs, deterministic=True)
                return uavdc.to_env_action(a, 20.0)

            res = uavdc.evaluate(g, policy, episodes=25, seed=1_000_000, vectorized=True)
        times = [m["completion_time"] for m in res]
        rows = [("SB3 TD3", cb.done, wall, sum(m["completed"] for m in res), np.mean(times), np.std(times, ddof=1))]

        trainer = Path(args.trainer)
        if trainer.exists():
            with tempfile.TemporaryDirectory() as d:
                run = Path(d) / "run"
                t0 = time.monotonic()
                subprocess.run([str(trainer), "--log", "warn", "train",
                                "--config", str(ROOT / "configs/quickstart.toml"),
                                "--run-dir", str(run), "--episodes", str(args.episodes), "--seed", str(args.seed),
                                "--no-progress", "--env", f"http://{address}"], check=True, stdout=subprocess.DEVNULL)
                t_wall = time.monotonic() - t0
                subprocess.run([str(trainer), "--log", "warn", "eval", "--checkpoint", str(run), "--env", f"http://{address}"],
                               check=True, stdout=subprocess.DEVNULL)
                r = json.loads((run / "eval.json").read_text())
                rows.append(("uavdc trainer", args.episodes, t_wall, round(r["completion_rate"] * r["episodes"]),
                             r["completion_time"]["mean"], r["completion_time"]["std"]))
        print(f"\n{'':<14} {'episodes':>8} {'wall-clock [s]':>15} {'completed':>10} {'completion time [s]':>22}")
        for name, eps, w, done, m, s in rows:
            print(f"{name:<14} {eps:>8} {w:>15.1f} {done:>7}/25 {m:>14.2f} ± {s:.2f}")
    finally:
        if server is not None:
            server.stop()
            server.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
