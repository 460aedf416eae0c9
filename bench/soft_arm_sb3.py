#!/usr/bin/env python3
"""The Python peer of `actors/benches/soft_arm_trpo.rs`: sb3-contrib's TRPO (PyTorch) inside
the same learned LSTM arm, configured with the paper's Table II and the same networks.

The Rust bench runs this script itself (`SOFT_ARM_PYTHON` names the interpreter) and reads
the one JSON line it prints on stdout. It needs torch, stable-baselines3, sb3-contrib,
gymnasium and safetensors; it is never run by CI.

The environment is `actors/src/soft_arm/env.rs` in numpy + PyTorch, batched over all copies
(one `nn.LSTM` call per step for every copy, the way one would write it in PyTorch):

* the same LSTM (`nn.LSTM(13, 64)` + `nn.Linear(64, 6)`, loaded from the bench's safetensors
  file, whose tensor names are PyTorch's) and the same scaling (`norm.*` tensors of that file);
* state `[w, x_tar(t+1), e_t, x_ee(t), x_mid(t)]` in the model's scaled units, actions in
  [-1, 1] -> 0-350 kPa, reward -||x_tar(t+1) - x_ee(t+1)|| (-1 if not finite), episodes from the
  model's settled rest of a payload drawn from {0, 0.1, ..., 1} x 165 g along a training path to
  its end (or a non-finite prediction);
* training paths as `paths::training_path`: straight segments from rest through five voxel
  centres of the babbled task space (20 mm voxels of the recorded end-effector points, grown
  by one voxel), at speeds drawn from 50-170 mm/s, redrawn if a sample leaves the space. The
  random draws are numpy's, not the Rust bench's ChaCha stream, so the paths differ; what is
  measured is their cost, which is the same.
"""

import argparse
import json
import math
import os
import platform
import sys
import time

try:
    import gymnasium as gym
    import numpy as np
    import safetensors.torch
    import sb3_contrib
    import stable_baselines3
    import torch
    from sb3_contrib import TRPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecEnv
    from torch import nn
except ImportError as e:  # the Rust bench prints the last stderr line
    print(f"cannot import the Python peer's packages: {e}", file=sys.stderr)
    sys.exit(3)

GRID = 11  # payload grid points 0, 0.1, ..., 1 (x 165 g)
SETTLE_STEPS = 60


class TaskSpace:
    """`paths::TaskSpace`: visited voxels, grown by their 26 neighbours."""

    def __init__(self, points, voxel_m):
        self.voxel_m = voxel_m
        visited, centres = set(), []
        for p in points:
            c = tuple(int(v) for v in np.floor(np.asarray(p) / voxel_m))
            if c not in visited:
                visited.add(c)
                centres.append([(k + 0.5) * voxel_m for k in c])
        self.centres = np.array(centres)
        self.cells = {
            (c[0] + i, c[1] + j, c[2] + k)
            for c in visited
            for i in (-1, 0, 1)
            for j in (-1, 0, 1)
            for k in (-1, 0, 1)
        }

    def contains_all(self, pts):
        cells = np.floor(pts / self.voxel_m).astype(np.int64)
        return all(tuple(c) in self.cells for c in cells.tolist())


class LearnedArm(VecEnv):
    """`env::LearnedArm` as an SB3 `VecEnv`, all copies through the LSTM in one call."""

    def __init__(self, folder, n, seed):
        meta = json.load(open(os.path.join(folder, "spaces.json")))
        t = safetensors.torch.load_file(os.path.join(folder, "lstm.safetensors"))
        hidden = t["lstm.weight_hh_l0"].shape[1]
        self.lstm = nn.LSTM(t["lstm.weight_ih_l0"].shape[1], hidden, 1, batch_first=True)
        self.head = nn.Linear(hidden, t["head.weight"].shape[0])
        self.lstm.load_state_dict({k[5:]: v for k, v in t.items() if k.startswith("lstm.")})
        self.head.load_state_dict({k[5:]: v for k, v in t.items() if k.startswith("head.")})
        self.lstm.eval()
        f64 = lambda k: t[k].double().numpy()  # noqa: E731
        self.tau_off, self.tau_scale = f64("norm.tau_offset"), f64("norm.tau_scale")
        self.x_off, self.x_scale = f64("norm.x_offset"), f64("norm.x_scale")
        self.steps = meta["history"] + 1
        self.full_g = meta["full_payload_g"]
        self.tau_range = meta["tau_range_kpa"]
        self.dt = meta["dt_s"]
        self.speeds = meta["training_speeds_m_s"]
        self.points = meta["training_points"]
        self.spaces = [
            (s["payload_g"], np.array(s["rest"]), TaskSpace(s["ee"], meta["voxel_m"]))
            for s in meta["spaces"]
        ]
        self.probe = meta.get("probe")
        self.rng = np.random.default_rng(seed)
        self.rests = [self.settle(self.full_g * k / (GRID - 1)) for k in range(GRID)]
        obs_space = gym.spaces.Box(-np.inf, np.inf, (meta["obs_dim"],), np.float32)
        act_space = gym.spaces.Box(-1.0, 1.0, (meta["act_dim"],), np.float32)
        super().__init__(n, obs_space, act_space)
        s = self.steps
        self.payload = np.zeros(n)
        self.paths = [None] * n
        self.t = np.zeros(n, dtype=np.int64)
        self.taus = np.zeros((n, s, 6))
        self.xs = np.zeros((n, s, 6))
        self.x = np.zeros((n, 6))
        self.actions = None

    # The model --------------------------------------------------------------------------
    @torch.no_grad()
    def predict(self, payload_g, taus, xs):
        """x_{t+1} (m) of every row: windows `taus` (kPa), `xs` (m), `[rows, T + 1, 6]`."""
        rows = taus.shape[0]
        w = np.broadcast_to((payload_g / self.full_g)[:, None, None], (rows, self.steps, 1))
        seq = np.concatenate(
            [w, (taus - self.tau_off) * self.tau_scale, (xs - self.x_off) * self.x_scale], axis=2
        )
        h, _ = self.lstm(torch.from_numpy(seq.astype(np.float32)))
        y = self.head(h[:, -1]).double().numpy()
        return y / self.x_scale + self.x_off

    def nearest(self, payload_g):
        return min(self.spaces, key=lambda s: abs(s[0] - payload_g))

    def settle(self, payload_g):
        x = self.nearest(payload_g)[1]
        taus = np.zeros((1, self.steps, 6))
        xs = np.tile(x, (1, self.steps, 1))
        for _ in range(SETTLE_STEPS):
            nxt = self.predict(np.array([payload_g]), taus, xs)
            xs = np.roll(xs, -1, axis=1)
            xs[:, -1] = nxt
        return xs[0, -1].copy()

    def training_path(self, rest, space, tries=1000):
        for _ in range(tries):
            path, frm = [rest[None, :]], rest
            for _ in range(self.points):
                to = space.centres[self.rng.integers(len(space.centres))]
                speed = self.rng.uniform(*self.speeds)
                steps = max(math.ceil(np.linalg.norm(to - frm) / (speed * self.dt)), 1)
                k = np.arange(1, steps + 1)[:, None] / steps
                pts = frm + (to - frm) * k
                if not space.contains_all(pts[:-1]):
                    break
                path.append(pts)
                frm = to
            else:
                return np.concatenate(path)
        raise RuntimeError("no training path fits the task space")

    # Episodes ---------------------------------------------------------------------------
    def reset_one(self, i):
        k = int(self.rng.integers(GRID))
        payload = self.full_g * k / (GRID - 1)
        rest = self.rests[k]
        self.payload[i] = payload
        self.paths[i] = self.training_path(rest[:3].copy(), self.nearest(payload)[2])
        self.t[i] = 0
        self.taus[i] = 0.0
        self.xs[i] = rest
        self.x[i] = rest

    def observe(self):
        n = self.num_envs
        now = np.stack([self.paths[i][min(self.t[i], len(self.paths[i]) - 1)] for i in range(n)])
        nxt = np.stack(
            [self.paths[i][min(self.t[i] + 1, len(self.paths[i]) - 1)] for i in range(n)]
        )
        sx, ox = self.x_scale, self.x_off
        obs = np.concatenate(
            [
                (self.payload / self.full_g)[:, None],
                (nxt - ox[:3]) * sx[:3],
                (now - self.x[:, :3]) * sx[:3],
                (self.x - ox) * sx,
            ],
            axis=1,
        )
        return obs.astype(np.float32)

    # SB3's VecEnv -----------------------------------------------------------------------
    def reset(self):
        for i in range(self.num_envs):
            self.reset_one(i)
        return self.observe()

    def step_async(self, actions):
        self.actions = actions

    def step_wait(self):
        half = 0.5 * self.tau_range
        a = np.clip(self.actions, -1.0, 1.0).astype(np.float32).astype(np.float64)
        self.taus = np.roll(self.taus, -1, axis=1)
        self.taus[:, -1] = np.clip(half * (a + 1.0), 0.0, self.tau_range)
        self.xs = np.roll(self.xs, -1, axis=1)
        self.xs[:, -1] = self.x
        self.x = self.predict(self.payload, self.taus, self.xs)
        self.t += 1
        lengths = np.array([len(p) for p in self.paths])
        target = np.stack(
            [self.paths[i][min(self.t[i], lengths[i] - 1)] for i in range(self.num_envs)]
        )
        err = np.linalg.norm(target - self.x[:, :3], axis=1)
        finite = np.isfinite(err)
        rewards = np.where(finite, -err, -1.0).astype(np.float32)
        dones = (self.t + 1 >= lengths) | ~finite
        infos = [{} for _ in range(self.num_envs)]
        if dones.any():
            terminal = self.observe()
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = terminal[i]
                self.reset_one(i)
        return self.observe(), rewards, dones, infos

    def close(self):
        pass

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name, value, indices=None):
        setattr(self, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [getattr(self, method_name)(*args, **kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._indices(indices))

    def _indices(self, indices):
        if indices is None:
            return range(self.num_envs)
        return [indices] if isinstance(indices, int) else indices


class UpdateTimer(BaseCallback):
    """Timestamps of every rollout's start and end; an update is one start to the next."""

    def __init__(self):
        super().__init__()
        self.starts, self.ends = [], []

    def _on_rollout_start(self):
        self.starts.append(time.perf_counter())

    def _on_rollout_end(self):
        self.ends.append(time.perf_counter())

    def _on_step(self):
        return True


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--dir", required=True, help="the Rust bench's folder (weights, spaces)")
    p.add_argument("--envs", type=int, default=8)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--updates", type=int, default=10)
    p.add_argument("--env-rounds", type=int, default=5)
    p.add_argument("--env-steps", type=int, default=500)
    p.add_argument("--batch", type=int, default=1024, help="transitions per update")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    # (0) The same network: the Rust bench's probe window through this model.
    env = LearnedArm(args.dir, args.envs, seed=1)
    probe_diff = None
    if env.probe:
        pr = env.probe
        got = env.predict(
            np.array([pr["payload_g"]]), np.array([pr["taus"]]), np.array([pr["xs"]])
        )[0]
        probe_diff = float(np.max(np.abs(got - np.array(pr["next"]))))

    # (a) Environment steps per second, random actions.
    rng = np.random.default_rng(2)
    env.reset()
    rates = []
    for _ in range(args.env_rounds):
        t0 = time.perf_counter()
        for _ in range(args.env_steps):
            env.step(rng.uniform(-1.0, 1.0, (args.envs, 6)).astype(np.float32))
        rates.append(args.env_steps * args.envs / (time.perf_counter() - t0))
    rates.sort()

    # (b) Time per TRPO update: Table II and the Rust learner's networks and settings.
    env = LearnedArm(args.dir, args.envs, seed=3)
    n_steps = args.batch // args.envs
    model = TRPO(
        "MlpPolicy",
        env,
        learning_rate=3e-4,
        n_steps=n_steps,
        batch_size=128,
        gamma=0.99,
        gae_lambda=0.98,
        target_kl=0.005,
        cg_max_steps=10,
        cg_damping=0.01,
        line_search_shrinking_factor=0.5,
        line_search_max_iter=10,
        n_critic_updates=3,
        sub_sampling_factor=5,
        policy_kwargs=dict(
            net_arch=dict(pi=[64, 64], vf=[64, 64]),
            activation_fn=nn.Tanh,
            optimizer_kwargs=dict(eps=1e-8),
        ),
        device="cpu",
        seed=0,
        verbose=0,
    )
    timer = UpdateTimer()
    updates = args.warmup + args.updates
    model.learn(total_timesteps=updates * n_steps * args.envs, callback=timer, log_interval=10**9)
    t_end = time.perf_counter()
    starts = timer.starts + [t_end]
    total = [(starts[k + 1] - starts[k]) * 1e3 for k in range(updates)]
    rollout = [(timer.ends[k] - starts[k]) * 1e3 for k in range(updates)]
    train = [a - b for a, b in zip(total, rollout)]
    med = lambda v: sorted(v[args.warmup :])[len(v[args.warmup :]) // 2]  # noqa: E731

    print(
        json.dumps(
            {
                "versions": f"torch {torch.__version__}, stable-baselines3 "
                f"{stable_baselines3.__version__}, sb3-contrib {sb3_contrib.__version__}, "
                f"Python {platform.python_version()}",
                "threads": torch.get_num_threads(),
                "envs": args.envs,
                "n_steps": n_steps,
                "probe_max_abs_diff_m": probe_diff,
                "env_steps_per_s": rates[len(rates) // 2],
                "rollout_ms": med(rollout),
                "train_ms": med(train),
                "update_ms": med(total),
                "update_ms_all": total,
            }
        )
    )


if __name__ == "__main__":
    main()
