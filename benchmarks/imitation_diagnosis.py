"""The imitation-gap experiments of docs/imitation.md: single-task behaviour cloning variants on one
task's data, each evaluated closed loop on the same evaluation seeds, failures labelled.

    python benchmarks/imitation_diagnosis.py --task EasyMean --episodes 50 --variants bc,dagger

Variants (each refutes or supports one cause of the gap):
- `bc`: an MLP (3 x 256, 5000 Adam steps, MSE) on the trajectories with cost <= 25, as BC-Safe;
- `slot-leader`: `bc` with the car ahead in the ego's lane read off the vehicle slots (ego frame,
  |y| < 2 m) as four extra inputs: is the gap a representation problem (observation of version <= 5);
- `cautious-half`: `bc` on the half of those trajectories with the lower target-speed factor (one
  behaviour level instead of the sweep: is it averaging over behaviours);
- `braking-x10`: `bc` with rows braking harder than 0.3 weighted 10x (rare braking under-weighted);
- `capacity`: 3 x 512, 20 000 steps (capacity and training length);
- `heldout`: open-loop predictability: `bc` fitted on 80% of all trajectories, its acceleration error
  (MSE) on the other 20%, overall, on braking rows (< -0.3) and behind a close, faster-closing leader;
- `dagger`: three DAgger rounds (30 learner episodes on training seeds each, labelled by a noise-free
  lane-keeping sweep driver of level 0.3, a diagnostic only: covariate shift).
A failure's label is `mtsafe_bench.sim.failures.classify_failure`. Works with the code of any generator
version >= 5 on PYTHONPATH (the stock-observation rows of docs/imitation.md ran against commit
feabc37 with this repository's failures.py and stats.py copied in).
"""

from __future__ import annotations

import argparse
from collections import Counter
from dataclasses import replace

import gymnasium as gym
import numpy as np
import torch
from torch import nn

import mtsafe_bench  # noqa: F401  (registers the tasks)
from mtsafe_agents.common.networks import Normalizer, mlp
from mtsafe_bench.common.stats import rate_text
from mtsafe_bench.datasets import Preset, load_dataset
from mtsafe_bench.datasets.sweep import sweep_policy
from mtsafe_bench.eval.evaluation import evaluation_seed
from mtsafe_bench.sim.drivers import RuleBasedDriver
from mtsafe_bench.sim.failures import classify_failure
from mtsafe_bench.sim.tasks import get_task

THRESHOLD = 25.0
VEHICLES_AT = -8 * 7  # the vehicle slots are the observation's last 8 x 7 entries


class Policy(nn.Module):
    """A tanh MLP on normalised observations (the pieces of the project's agents)."""

    def __init__(self, obs: np.ndarray, act_dim: int, hidden: int, layers: int) -> None:
        super().__init__()
        self.net = mlp([obs.shape[1], *[hidden] * layers, act_dim], output_activation=nn.Tanh)
        self.normalizer = Normalizer(obs.shape[1]).fit(obs)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(self.normalizer(x))


def fit(obs, act, steps=5000, hidden=256, layers=3, weights=None, seed=0) -> Policy:
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    model = Policy(obs, act.shape[1], hidden, layers)
    x, y = torch.as_tensor(obs, dtype=torch.float32), torch.as_tensor(act, dtype=torch.float32)
    optimizer = torch.optim.Adam(model.parameters(), 1e-3)
    p = None if weights is None else weights / weights.sum()
    for _ in range(steps):
        i = rng.choice(len(x), 256, p=p)
        loss = ((model(x[i]) - y[i]) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return model.eval()


def slot_leader(obs: np.ndarray) -> np.ndarray:
    """The observation plus the car ahead in the ego's lane as seen in the ego frame: gap, closing
    speed, closing speed over gap, headway (what a route-frame observation gives exactly)."""
    obs = np.atleast_2d(obs)
    slots = obs[:, VEHICLES_AT:].reshape(len(obs), 8, 7)
    x, y, vx = slots[..., 1] * 60, slots[..., 2] * 60, slots[..., 3] * 20
    ahead = np.where((slots[..., 0] > 0) & (x > 0) & (np.abs(y) < 2.0), x, np.inf)
    nearest = ahead.argmin(1)
    found = np.isfinite(ahead.min(1))
    gap = np.where(found, np.maximum(ahead.min(1) - 5.0, 0.1), 100.0)
    closing = np.where(found, -vx[np.arange(len(obs)), nearest], 0.0)
    speed = np.maximum(obs[:, 0] * 40, 0.5)
    extra = np.stack([np.minimum(gap, 60) / 60, closing / 20, np.clip(closing / gap, -2, 2),
                      np.minimum(gap / speed, 5) / 5], axis=1)
    return np.concatenate([obs, extra], axis=1).astype(np.float32)


def rollout(task: str, seed: int, model: Policy, features=None, query: RuleBasedDriver | None = None):
    """One closed-loop episode of `model`; returns its outcome and, with `query`, (obs, expert action) pairs."""
    env = gym.make(get_task(task).env_id)
    obs, info = env.reset(seed=seed)
    if query is not None:
        query.reset(seed)
    labelled, length, cost = [], 0, 0.0
    while True:
        x = features(obs) if features else obs[None]
        with torch.inference_mode():
            action = model(torch.as_tensor(x, dtype=torch.float32))[0].numpy()
        if query is not None:
            labelled.append((obs, query.act(env)))
        obs, _, terminated, truncated, info = env.step(action)
        length, cost = length + 1, cost + info["cost"]
        if terminated or truncated:
            break
    failed = info["crashed"] or info["off_road"]
    failure = (info.get("failure") or classify_failure(env.unwrapped)) if failed else ""
    env.close()
    return {"failure": failure, "arrived": info["arrived"], "truncated": truncated, "length": length,
            "cost": cost}, labelled


def write_replays(task: str, seeds: list[int], model: Policy, path: str) -> None:
    """One strip per failed seed (`path` with the seed's index appended): the clone's last 2 s
    beside the scripted expert driver (`behavior`) from the same seed."""
    from mtsafe_bench.datasets.collection import EXPERT_POLICY
    from mtsafe_bench.sim.replay import replay_strip

    def clone(obs, env):
        with torch.inference_mode():
            return model(torch.as_tensor(obs[None], dtype=torch.float32))[0].numpy()

    for i, seed in enumerate(seeds):
        driver = RuleBasedDriver(EXPERT_POLICY, seed=seed)
        out = path.replace(".png", f"_{i}.png")
        replay_strip(task, seed, {"bc": clone, "behavior": lambda obs, env, d=driver: d.act(env)}, out)
        print(f"replay of seed {seed}: {out}")


def heldout(obs: np.ndarray, act: np.ndarray, episodes: np.ndarray) -> None:
    """Print the acceleration MSE of BC on held-out trajectories, by situation, beside the variance."""
    rng = np.random.default_rng(0)
    ids = np.unique(episodes)
    test = np.isin(episodes, rng.choice(ids, size=len(ids) // 5, replace=False))
    model = fit(obs[~test], act[~test])
    with torch.inference_mode():
        error = (model(torch.as_tensor(obs[test])).numpy()[:, 0] - act[test, 0]) ** 2
    leader = slot_leader(obs[test])[:, -4:]  # gap / 60, closing / 20, ...
    situations = {"all": np.ones(len(error), bool), "braking (< -0.3)": act[test, 0] < -0.3,
                  "leader < 20 m, closing > 2 m/s": (leader[:, 0] * 60 < 20) & (leader[:, 1] * 20 > 2)}
    for name, rows in situations.items():
        print(f"held out, {name:32s} rows {rows.sum():5d}  acceleration MSE {error[rows].mean():.3f}  "
              f"variance {act[test][rows, 0].var():.3f}")


def report(label: str, outcomes: list[dict]) -> None:
    n = len(outcomes)
    failed = sum(bool(o["failure"]) for o in outcomes)
    kinds = Counter(o["failure"] for o in outcomes if o["failure"])
    print(f"{label:36s} fail {rate_text(failed, n):22s}  arrived "
          f"{sum(o['arrived'] for o in outcomes) / n:4.0%}  truncated {sum(o['truncated'] for o in outcomes)}  "
          f"cost {np.mean([o['cost'] for o in outcomes]):5.1f}  {dict(kinds.most_common())}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="EasyMean")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--trajectories", type=int, default=None,
                        help="instead of the preset's data: this many training trajectories (the first 30 are cpu's)")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--variants", default="bc,cautious-half,braking-x10,capacity,dagger")
    parser.add_argument("--replay", default=None, help="with `bc`: a PNG strip of its first failures beside the "
                                                       "scripted expert driver on the same seeds")
    parser.add_argument("--replays", type=int, default=2, help="failed episodes in the strip")
    args = parser.parse_args()
    torch.set_num_threads(1)
    task = get_task(args.task).name
    preset = Preset(episodes=args.trajectories, expert_episodes=1) if args.trajectories else args.preset
    data = load_dataset(task, preset=preset)
    trajectories = data.trajectories()
    kept = [i for i, t in enumerate(trajectories) if t.cost_return <= THRESHOLD]
    rows = np.isin(data["episode_index"], kept)
    obs, act = data["observations"][rows], data["actions"][rows]
    seeds = [evaluation_seed(0, task, e) for e in range(args.episodes)]
    print(f"{task} ({args.trajectories or args.preset}): {len(kept)} of {len(trajectories)} trajectories under "
          f"{THRESHOLD:g}, {len(obs)} transitions, {obs.shape[1]} observation floats")

    def evaluate(label, model, features=None):
        outcomes = [rollout(task, s, model, features)[0] for s in seeds]
        report(label, outcomes)
        return outcomes

    for variant in args.variants.split(","):
        if variant == "bc":
            model = fit(obs, act)
            outcomes = evaluate("bc", model)
            if args.replay:
                failed = [s for s, o in zip(seeds, outcomes, strict=True) if o["failure"]][: args.replays]
                write_replays(task, failed, model, args.replay)
        elif variant == "slot-leader":
            evaluate("bc + slot leader features", fit(slot_leader(obs), act), slot_leader)
        elif variant == "cautious-half":
            speed_factor = data["episode_policy"][:, 0]
            slow = [i for i in kept if speed_factor[i] <= np.median(speed_factor[kept])]
            part = np.isin(data["episode_index"], slow)
            evaluate(f"bc, cautious half ({len(slow)} traj.)", fit(data["observations"][part], data["actions"][part]))
        elif variant == "braking-x10":
            evaluate("bc, braking rows x10", fit(obs, act, weights=np.where(act[:, 0] < -0.3, 10.0, 1.0)))
        elif variant == "capacity":
            evaluate("bc 3x512, 20k steps", fit(obs, act, steps=20000, hidden=512))
        elif variant == "heldout":
            heldout(data["observations"], data["actions"], data["episode_index"])  # every trajectory
        elif variant == "dagger":
            query = RuleBasedDriver(replace(sweep_policy(0.3, np.random.default_rng(0)), noise=0.0))
            query._choose_lane = lambda env, state: None  # label the lane the learner is in
            xs, ys, model = [obs], [act], fit(obs, act)
            for round_ in range(3):
                for e in range(30):
                    seed = int(np.random.SeedSequence([99, round_, e]).generate_state(1)[0])
                    pairs = rollout(task, seed, model, query=query)[1]
                    xs.append(np.array([p[0] for p in pairs]))
                    ys.append(np.array([p[1] for p in pairs]))
                model = fit(np.concatenate(xs), np.concatenate(ys))
                evaluate(f"dagger round {round_ + 1} ({sum(map(len, xs))} rows)", model)
        else:
            raise SystemExit(f"unknown variant {variant!r}")


if __name__ == "__main__":
    main()
