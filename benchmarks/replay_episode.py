"""Replay a reported evaluation episode step by step: what the agent saw and did until it ended.

    python benchmarks/replay_episode.py --run runs/reproduce-cpu --agent cdcp --task MediumSparse --episode 9
        [--protocol standard] [--seed 0] [--threshold 25] [--features give_way_distance,conflict_time,path_gap]
        [--model <run>/models/<agent>-<hash>/all-s0/model]

The episode's record under `<run>/results/<protocol>/` names what was reported: the model's seed,
the selected snapshot (`snapshot_step`), the tuned evaluation settings (`tuned`) and, in records
written since f582fa6, the model (`model_id`). The model is loaded from `<run>/models/` as the
runner saved it (`--model` where several configurations of the agent could have played it), given
the preset's evaluation-only settings and then the tuned ones (as the runner gives them), and runs
the episode alone (an episode's actions do not depend on its batch: docs/protocols.md), so its summary must
equal the record's; the script says whether it does. Printed per step: the action, the ego's speed,
the speed limit, the progress along the route, the time headway and the chosen observation
features (normalised as the agent sees them; `sim.observation.feature_names`).
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np
import torch
from gymnasium.vector import SyncVectorEnv

import mtsafe_bench.eval.evaluation as evaluation
from mtsafe_bench.eval.protocols import get_protocol
from mtsafe_bench.eval.registry import get_agent
from mtsafe_bench.eval.results import model_id, read_results
from mtsafe_bench.eval.runner import task_contexts
from mtsafe_bench.eval.selection import evaluated_agent
from mtsafe_bench.sim.env import SafeDrivingEnv
from mtsafe_bench.sim.observation import feature_names

STEP_INFO = ("speed", "speed_limit", "progress", "time_headway")


class RecordingVectorEnv(SyncVectorEnv):
    """A SyncVectorEnv that keeps every step's actions, observations and infos."""

    steps: list = []

    def step(self, actions):
        out = super().step(actions)
        RecordingVectorEnv.steps.append((np.array(actions, copy=True), out[0].copy(), out[4]))
        return out


def current_hashes(label: str, protocol: str, preset: str) -> set[str]:
    """The results hashes the current code gives the agent `label` (`cdcp` or `cdcp[keep_conditions=0.2]`)
    under `protocol`, with and without selection and tuning: its records are read before an older
    rule's, which stay beside them."""
    from mtsafe_bench.cli import _parse_config
    from mtsafe_bench.eval.runner import plan_run

    name, _, rest = label.partition("[")
    config = _parse_config([item for item in rest.rstrip("]").split(",") if item], None)
    return {plan_run(name, protocol, preset, config, select=select, tune=tune).config_hash
            for select in (True, False) for tune in (True, False)}


def find_record(run: Path, protocol: str, agent: str, task: str, seed: int, episode: int, threshold: float,
                preset: str = "cpu") -> dict:
    current = current_hashes(agent, protocol, preset)
    paths = sorted((run / "results" / protocol).glob("*.jsonl"),
                   key=lambda path: (path.stem.rpartition("-")[2] not in current, path.name))
    for record in read_results(paths):
        if (record["agent"], record["task"], record["seed"], record["episode"], float(record["threshold"])) == \
                (agent, task, seed, episode, threshold):
            return record
    raise SystemExit(f"no {protocol} record of {agent} {task} seed {seed} episode {episode} at threshold "
                     f"{threshold:g} under {run}")


def find_model(run: Path, agent: str, split: str, seed: int, record: dict) -> Path:
    """The model that played `record`: the one its `model_id` names, else the only model of the agent
    and seed under `<run>/models/` (configurations of one agent, e.g. p_beta's, each have their own)."""
    pattern = re.compile(rf"{re.escape(agent.replace(':', '.'))}-[0-9a-f]{{16}}")
    candidates = [path for path in sorted((run / "models").glob(f"*/{split}-s{seed}/model"))
                  if pattern.fullmatch(path.parent.parent.name)]
    if "model_id" in record:
        candidates = [path for path in candidates if model_id(path) == record["model_id"]]
    if len(candidates) != 1:
        raise SystemExit(f"{len(candidates)} trained models of {agent} seed {seed} under {run / 'models'} could have "
                         f"played this episode; name one with --model")
    return candidates[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--agent", required=True, help="the agent's label in the records, e.g. cdcp or "
                        "'cdcp[keep_conditions=0.2]'")
    parser.add_argument("--task", required=True)
    parser.add_argument("--episode", type=int, required=True)
    parser.add_argument("--protocol", default="standard")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threshold", type=float, default=25.0)
    parser.add_argument("--preset", default="cpu", help="the run's preset (its current results are read first)")
    parser.add_argument("--features", default="give_way_distance,conflict_time,path_gap,crossing_gap")
    parser.add_argument("--model", type=Path, help="the trained model file, where the run holds several")
    args = parser.parse_args()
    torch.set_num_threads(1)  # as the evaluation workers

    record = find_record(args.run, args.protocol, args.agent, args.task, args.seed, args.episode, args.threshold,
                         args.preset)
    protocol = get_protocol(args.protocol)
    name = args.agent.split("[")[0]  # a label such as cdcp[keep_conditions=0.2] is a configuration of cdcp
    model = args.model or find_model(args.run, name, protocol.train_split, args.seed, record)
    step = record.get("snapshot_step")
    snapshot = None if step is None else model.parent / "snapshots" / f"{int(step):08d}.pt"
    entry = get_agent(name)
    agent = evaluated_agent(entry.cls, name, model, snapshot if snapshot and snapshot.exists() else None,
                            entry.create(preset=record["preset"]).config, record.get("tuned"))

    evaluation.SyncVectorEnv = RecordingVectorEnv
    context = task_contexts([args.task], protocol, record["preset"], protocol.train_threshold)[args.task]
    summaries: list[dict] = []
    evaluation.evaluate_batch(agent, [(context, args.threshold, args.episode)], args.seed, summaries.append)
    replayed = summaries[0]

    index = {name: i for i, name in enumerate(feature_names(SafeDrivingEnv.default_config()["observed_vehicles"]))}
    wanted = [f for f in args.features.split(",") if f]
    unknown = [f for f in wanted if f not in index]
    if unknown:
        raise SystemExit(f"unknown features {unknown}; see mtsafe_bench.sim.observation.feature_names")
    print(f"{args.agent} {args.task} episode {args.episode} (seed {args.seed}, threshold {args.threshold:g}, "
          f"snapshot {step}, settings {record.get('tuned') or 'the preset'})")
    for t, (action, observations, info) in enumerate(RecordingVectorEnv.steps):
        if "speed" not in info:  # the step that ended the episode reports through final_info
            info = info.get("final_info", {})
        values = " ".join(f"{k}={float(np.asarray(info[k])[0]):7.2f}" for k in STEP_INFO if k in info)
        features = " ".join(f"{f}={observations[0, index[f]]:.2f}" for f in wanted)
        print(f"t={t:4d} action=({action[0, 0]:+.2f}, {action[0, 1]:+.2f}) {values} {features}")
    same = all(np.isclose(replayed[k], record[k]) for k in ("reward", "cost", "length"))
    print(f"replayed: failure {replayed['failure'] or '-'}, length {replayed['length']}, reward "
          f"{replayed['reward']:.2f}, cost {replayed['cost']:.2f}; the record: failure {record.get('failure') or '-'}, "
          f"length {record['length']}, reward {record['reward']:.2f}, cost {record['cost']:.2f} "
          f"({'the same episode' if same else 'NOT the same episode: another machine or code version?'})")


if __name__ == "__main__":
    main()
