"""How a run's trained model steers on dataset states: a least-squares fit of its first action's
steering on the heading error and the lateral offset, beside the same fit of the data's steering.

    python benchmarks/steering_probe.py --run runs/reproduce-cpu --agent cdcp --task EasyMean
        [--seed 0] [--states 256] [--snapshot 3000 | final]

A lane-keeping driver steers against both (negative coefficients); a model that has not learnt to
correct its offset drifts off straight roads however well it follows the road's heading. Each state
gets its dataset history, a fresh episode context at threshold 25 and the settings the runner would
give the model (`benchmarks/validate.py`'s lookup).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

FEATURES = ("sin_heading_error", "lateral_offset")


def fit(features: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, float]:
    """Coefficients of `target` on `features` (with an intercept) and the fit's R^2."""
    design = np.column_stack([features, np.ones(len(target))])
    coef, *_ = np.linalg.lstsq(design, target, rcond=None)
    residual = target - design @ coef
    return coef[:-1], float(1 - residual.var() / target.var())


def main() -> None:
    import torch
    from replay_episode import find_model
    from validate import reported_setting

    from mtsafe_bench.eval.protocols import get_protocol
    from mtsafe_bench.eval.registry import get_agent
    from mtsafe_bench.eval.runner import standard_training_data
    from mtsafe_bench.eval.selection import evaluated_agent
    from mtsafe_bench.sim.observation import feature_names

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--agent", required=True)
    parser.add_argument("--task", required=True)
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--states", type=int, default=256)
    parser.add_argument("--snapshot", help="a snapshot step, or final (default: the one the records report)")
    args = parser.parse_args()

    torch.set_num_threads(1)
    protocol, entry = get_protocol("standard"), get_agent(args.agent)
    model = find_model(args.run, args.agent, protocol.train_split, args.seed, {})
    step, tuned = reported_setting(args.run, args.agent, args.seed, model, args.preset)
    if args.snapshot is not None:
        step = None if args.snapshot == "final" else int(args.snapshot)
    snapshot = None if step is None else model.parent / "snapshots" / f"{step:08d}.pt"
    agent = evaluated_agent(entry.cls, entry.name, model, snapshot if snapshot and snapshot.exists() else None,
                            entry.create(preset=args.preset).config, tuned)
    data = standard_training_data([args.task], args.preset, workers=1)
    arrays, context = data.datasets[args.task].data, data.contexts[args.task]
    observations, actions, episodes = arrays["observations"], arrays["actions"], arrays["episode_index"]
    rng = np.random.default_rng(0)
    rows = rng.integers(2, len(observations), size=4 * args.states)
    rows = rows[episodes[rows - 2] == episodes[rows]][: args.states]  # two states of history in the same episode
    agent.reset([context.with_(cost_threshold=25.0, seed=i) for i in range(len(rows))])
    if hasattr(agent, "_history"):  # the planners keep the state history themselves
        agent._history = np.stack([observations[rows - 2], observations[rows - 1]], 1).astype(np.float32)
    steering = agent.act(observations[rows].astype(np.float32))[:, 1]
    names = feature_names(8)
    features = observations[rows][:, [names.index(f) for f in FEATURES]]
    print(f"{args.agent} seed {args.seed} at step {step or 'final'} on {len(rows)} {args.task} states: "
          "steering = a sin(heading error) + b lateral offset + c")
    for who, target in (("data", actions[rows, 1]), ("model", steering)):
        (a, b), r2 = fit(features, target)
        print(f"  {who:5s} a {a:+.3f}  b {b:+.3f}  (R^2 {r2:.2f}, steering std {target.std():.3f})")


if __name__ == "__main__":
    main()
