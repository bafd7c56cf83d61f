"""What the three diffusion agents (CDCP, CMTDiff, CMTDD) share: the configuration, training on
per-task batches of trajectory windows (Algorithm 1 of the CDCP paper), and acting by sampling a
plan with classifier-free guidance, with the return and cost conditions updated every step.

What the planners condition on is configuration (`PlannerConfig`): expert prompt pairs
(`use_prompt`, CDCP and CMTDiff), the task's text embedding (`use_text`, CDCP), the one-hot task ID
through an MLP (`use_task_id`, CMTDD), the state history tokens (`history_tokens`), the cost
condition (`use_cost`). What a subclass adds is a few small hooks:
- `guidance`: how the predictions are combined (default: classifier-free guidance on all
  conditions with weight `guidance_scale`; CDCP: Eq. 03);
- `target = "actions"` or `"states"`, and for states `plan_actions` / `projection` / the inverse
  dynamics (CMTDD);
- `combine` (CDCP's gradient loss synchronization), `auxiliary_loss` (CMTDD's inverse dynamics).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

from mtsafe_agents.common.denoiser import SequenceDenoiser
from mtsafe_agents.common.diffusion import Guidance, NoiseSchedule, condition_masks, diffusion_loss, sample
from mtsafe_agents.common.networks import Normalizer
from mtsafe_agents.common.sequences import PromptPool, TaskWindows, sample_windows, states_ahead, task_windows
from mtsafe_agents.common.torch_agent import TorchAgent, adam
from mtsafe_agents.common.trainer import train
from mtsafe_bench.eval.agent import AgentError, TaskContext, TrainingData
from mtsafe_bench.eval.tuning import BUDGETS, GRID_VERSION, scaled_grid
from mtsafe_bench.sim.tasks import get_task


@dataclass(frozen=True)
class PlannerConfig:
    """Hyper-parameters every diffusion planner has; defaults are the CDCP paper's table."""

    width: int = 256  # d of the embedding MLPs [input, d, 2d, d] and of GPT-2
    layers: int = 4  # GPT-2 n_layer
    heads: int = 2  # n_head
    inner: int = 1024  # n_inner
    dropout: float = 0.1  # resid_pdrop = attn_pdrop = embd_pdrop
    diffusion_steps: int = 200  # K
    horizon: int = 32  # h
    history: int = 2  # l: states in the observation history
    keep_conditions: float = 0.8  # p_beta: probability that a training row keeps its conditions
    batch_per_task: int = 64  # rows of every task in each batch
    lr: float = 2e-4
    ema_decay: float = 0.995  # the acting model is an exponential moving average of the trained one (0: off)
    ema_every: int = 10  # update the average every n steps with decay^n (as Diffuser: the same horizon, cheaper)
    gamma: float = 0.99  # discount of the reward-to-go condition R
    # discount of the cost-to-go condition C: 1 (undiscounted) makes it the same quantity as the test-time
    # remaining budget; the paper's 0.99 with one eta_C cannot match 75- to 600-step episodes (docs/agents.md)
    cost_gamma: float = 1.0
    prediction: str = "epsilon"  # the denoiser's output: epsilon (noise) or sample (x_0)
    first_action_weight: float = 1.0  # loss weight of the first sequence element against the others
    normalize_actions: bool = True  # diffuse actions standardised per dimension (steering's std is ~0.15)
    use_cost: bool = True  # the cost condition (False: return only)
    use_prompt: bool = True  # chi expert (state, action) pairs of the task as context tokens
    prompt_pairs: int = 20  # chi
    use_text: bool = True  # the task's frozen text embedding as a context token
    use_task_id: bool = False  # the one-hot task ID through an MLP as a context token
    history_tokens: bool = True  # the l last states as context tokens
    # where the diffusion step k enters GPT-2: "first" (as MTDiff) or "last" (just before x_k, so that the
    # conditions and context run once per plan, not once per denoising step: half a plan's time; CDCP's)
    step_token: str = "first"
    guidance_scale: float = 1.2  # CFG's w (w eps(y) + (1 - w) eps(none)); CDCP: kappa of Eq. 03
    temperature: float = 0.5  # alpha of low-temperature DDPM sampling
    initial_scale: float = 1.0  # std of the initial noise x_K (below 1: low-temperature DDIM)
    eta_reward: float = 0.9  # test-time R
    eta_cost: float = 0.9  # test-time C = eta_C x remaining budget / C_max
    # test-time R follows the budget: eta_R x (f + (1 - f) min(1, remaining budget / budget_reference)),
    # f = reward_floor; 1 keeps R = eta_R whatever the budget (the paper's Eq. 20)
    reward_floor: float = 1.0
    budget_reference: float = 25.0
    sampler: str = "ddpm"  # ddpm (all K steps) or ddim
    sampling_steps: int = 200  # DDIM steps (ignored by ddpm)
    replan_every: int = 1  # action chunking: execute this many actions of each plan
    steps: int = 200_000  # gradient steps
    checkpoint_every: int = 5000
    device: str = "auto"


# Sizes the diffusion planners share below `paper`, so that the three compare at equal cost. `cpu`
# trains on the `cpu` datasets, 6000 steps in under an hour of one core (docs/agents.md, docs/performance.md).
CPU_SIZES: dict[str, Any] = dict(width=128, layers=3, inner=512, dropout=0.0, diffusion_steps=100, horizon=8,
                                 prompt_pairs=5, batch_per_task=16, lr=5e-4, sampler="ddim",
                                 # 10 DDIM steps, not 5: with 5, CDCP's steering zig-zagged off straight roads and
                                 # its Hard cars stood at junctions (failed 26%, arrived 47% of its design
                                 # episodes; 10: 12%, 83%; docs/agents.md, "DDIM steps"); evaluation-only
                                 sampling_steps=10,
                                 steps=6000, checkpoint_every=1000, device="cpu",
                                 # test-time R and C: the paper's 0.9 asks for more reward-to-go than 90% of
                                 # our windows show, safe or not, and the planners drove into collisions
                                 # (docs/agents.md, "Why eta_R = eta_C = 0.3 ..."); evaluation-only, so no retraining
                                 eta_reward=0.3, eta_cost=0.3,
                                 # DDIM from x_K = 0, deterministic: sampling the behaviour drivers' action
                                 # noise too, CDCP failed 22-41% of its design episodes, from 0 6-30%
                                 # (docs/agents.md, "Deterministic sampling"); evaluation-only as well
                                 initial_scale=0.0,
                                 # two actions of each plan before replanning: half the evaluation's denoising, no
                                 # worse on 54 validation episodes of CDCP (failed 7 against 9, arrived 41
                                 # against 39; docs/agents.md, "Action chunking"); evaluation-only
                                 replan_every=2)
QUICK_SIZES = {**CPU_SIZES, **dict(width=64, layers=2, inner=256, prompt_pairs=4, batch_per_task=8, steps=1500,
                                   checkpoint_every=500, sampling_steps=3, ema_decay=0.99)}
TINY_SIZES = {**QUICK_SIZES, **dict(width=32, layers=1, inner=64, diffusion_steps=20, horizon=4, prompt_pairs=3,
                                    batch_per_task=4, lr=2e-3, steps=40, checkpoint_every=20, sampling_steps=2,
                                    ema_decay=0.9)}


def planner_presets(paper: PlannerConfig, extra: dict[str, dict[str, Any]] | None = None) -> dict[str, dict]:
    """An agent's PRESETS: `paper` as given, `cpu` / `quick` / `tiny` with the shared sizes, plus the
    agent's own `extra` settings per preset."""
    extra = extra or {}
    presets = {"paper": asdict(paper)}
    for name, sizes in (("cpu", CPU_SIZES), ("quick", QUICK_SIZES), ("tiny", TINY_SIZES)):
        presets[name] = asdict(replace(paper, **{**sizes, **extra.get(name, {})}))
    return presets


PLANNER_EVAL_KEYS = frozenset({"guidance_scale", "temperature", "initial_scale", "eta_reward", "eta_cost",
                               "reward_floor", "budget_reference", "sampler",
                               "sampling_steps", "replan_every", "device"})


class DiffusionPlanner(TorchAgent):
    """Base agent of the diffusion planners; see the module docstring for the hooks."""

    target = "actions"
    # the settings' values before they existed: older models load with them, and a config that holds
    # them keeps its hashes (the published results of the planners that do not use the settings)
    ABSENT_KEYS = {"step_token": "first", "reward_floor": 1.0, "budget_reference": 25.0}
    SLOT_STATE = ("_contexts", "_generators", "_rngs", "_cost_scale", "_threshold", "_spent", "_history", "_plan")

    def __init__(self, config: dict[str, Any] | None = None, preset: str = "quick", seed: int = 0) -> None:
        super().__init__(config, preset, seed)
        self._prompt_pools: dict[int, PromptPool] = {}

    @classmethod
    def tuning_grid(cls, config: dict[str, Any], version: int = GRID_VERSION) -> list[dict[str, Any]]:
        """The guidance weight (CDCP's kappa, CFG's w) at 3/4, 1 and 5/4 of the preset's, times the
        test-time (R, C) at (1/2, 1/2), (1, 1) and (1, 2) of the preset's, C's eta at most 1 (a
        condition never above the budget left): the same nine for every planner
        (`mtsafe_bench.eval.tuning`). eta_C alone doubles, not with eta_R: at eta_R = eta_C = 0.6
        CDCP failed 26 of 27 tuning episodes, while at eta_C = 0.6 with eta_R = 0.3 the models that
        sat far below their threshold followed it more steeply (docs/agents.md, "Threshold following").
        Version 1 (six): (R, C) at 1 and 1/2 only."""
        if version == 1:
            return scaled_grid(config, {"guidance_scale": (0.75, 1.0, 1.25), ("eta_reward", "eta_cost"): (1.0, 0.5)},
                               budget=BUDGETS[1])
        return scaled_grid(config, {"guidance_scale": (0.75, 1.0, 1.25),
                                    ("eta_reward", "eta_cost"): ((0.5, 0.5), (1.0, 1.0), (1.0, 2.0))},
                           cap={"eta_cost": 1.0})

    # -- hooks ------------------------------------------------------------------------------------
    def guidance(self) -> Guidance:
        """Classifier-free guidance on all conditions at once: w eps(R, C) + (1 - w) eps(none)."""
        return Guidance.cfg(self.config["guidance_scale"], tuple(True for _ in self.conditions()))

    def training_patterns(self) -> list[tuple[bool, ...]] | None:
        """Condition patterns a conditioned training row draws from (None: every non-empty subset);
        classifier-free guidance on all conditions needs only all-or-none."""
        return [tuple(True for _ in self.conditions())]

    def extra_modules(self, spec: dict[str, Any]) -> dict[str, nn.Module]:
        """Trainable modules beside the denoiser (CMTDD's inverse dynamics)."""
        return {}

    def auxiliary_loss(self, batch: dict[str, torch.Tensor]) -> torch.Tensor | None:
        """A per-row loss added to the diffusion loss, or None."""
        return None

    def combine(self, task_losses: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        """The training loss from the per-task losses: their plain mean."""
        return task_losses.mean(), {}

    def plan_actions(self, plan: torch.Tensor, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """The actions of a generated plan, (rows, n, act_dim), in the environment's units."""
        return self.net["act_norm"].unnormalize(plan) if "act_norm" in self.net else plan

    def projection(self, batch: dict[str, torch.Tensor]):
        """A function imposing known parts of the plan after every denoising step, or None."""
        return None

    # -- shared machinery -------------------------------------------------------------------------
    def conditions(self) -> tuple[str, ...]:
        return ("reward", "cost") if self.config["use_cost"] else ("reward",)

    def build(self, spec: dict[str, Any]) -> None:
        c = self.config
        x_dim = spec["act_dim"] if self.target == "actions" else spec["obs_dim"]
        if c["step_token"] not in ("first", "last"):
            raise AgentError(f"agent {self.name!r}: step_token must be 'first' or 'last', not {c['step_token']!r}")
        denoiser = SequenceDenoiser(x_dim, c["horizon"], self.conditions(), self.context_inputs(spec), c["width"],
                                    c["layers"], c["heads"], c["inner"], c["dropout"], self.state_context(),
                                    step_last=c["step_token"] == "last")
        model = nn.ModuleDict({"denoiser": denoiser, **self.extra_modules(spec)})
        parts = {"model": model, "obs_norm": Normalizer(spec["obs_dim"]), **self.side_modules(spec)}
        if self.target == "actions" and c["normalize_actions"]:
            parts["act_norm"] = Normalizer(spec["act_dim"])
        if c["ema_decay"] > 0:  # as Diffuser, Decision Diffuser and MTDiff act with EMA weights
            decay = c["ema_decay"] ** max(1, int(c["ema_every"]))
            parts["ema"] = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(decay))
        self.net = nn.ModuleDict(parts)
        # raw actions live in [-1, 1] and the predicted x_0 is clipped there; standardised actions are
        # clipped at 4 std (beyond the data's 1st-99th percentiles); standardised states are not clipped
        clip = (4.0 if c["normalize_actions"] else 1.0) if self.target == "actions" else None
        self.schedule = NoiseSchedule(c["diffusion_steps"], clip=clip, prediction=c["prediction"])

    def state_context(self) -> str | None:
        return None

    @property
    def needs_prompts(self) -> bool:
        return self.config["use_prompt"]

    def context_inputs(self, spec: dict[str, Any]) -> dict[str, tuple[int, int]]:
        """Context tokens: batch key -> (input width, token count), in token order."""
        c, inputs = self.config, {}
        if c["use_prompt"] and c["use_text"]:
            inputs["text"] = (spec["text_dim"], 1)
        if c["use_prompt"]:
            inputs["prompt"] = (spec["obs_dim"] + spec["act_dim"], c["prompt_pairs"])
        if c["use_task_id"]:
            inputs["task"] = (len(spec["tasks"]), 1)
        if c["history_tokens"]:
            inputs["observations"] = (spec["obs_dim"], c["history"])
        return inputs

    def context_features(self, context: TaskContext, rows: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """Per-row context inputs of one task beyond the state history: a prompt of chi expert pairs
        drawn per row (Algorithms 1-2), the task's text embedding, its one-hot task ID."""
        c, out = self.config, {}
        if c["use_prompt"]:
            out["prompt"] = self.prompt_pool(context).sample(c["prompt_pairs"], rng, rows)
            if c["use_text"]:
                out["text"] = np.repeat(context.text_embedding[None].astype(np.float32), rows, axis=0)
        if c["use_task_id"]:
            tasks = self.spec["tasks"]
            # a task outside the training set keeps its global index modulo the encoder's size (as the
            # task-ID baselines do: they cannot use an unseen task's prompts)
            index = tasks.index(context.task) if context.task in tasks else context.task_index % len(tasks)
            out["task"] = np.repeat(np.eye(len(tasks), dtype=np.float32)[index][None], rows, axis=0)
        return out

    def prompt_pool(self, context: TaskContext) -> PromptPool:
        """The context's expert pool, flattened once (a pool keeps its prompts, so ids stay unique)."""
        key = id(context.prompts)
        if key not in self._prompt_pools:
            self._prompt_pools[key] = PromptPool(context.prompts)
        return self._prompt_pools[key]

    def side_modules(self, spec: dict[str, Any]) -> dict[str, nn.Module]:
        """Modules outside the denoiser's optimiser (CDCP's task weights)."""
        return {}

    @property
    def denoiser(self) -> SequenceDenoiser:
        """The denoiser being trained."""
        return self.net["model"]["denoiser"]

    def acting_model(self) -> nn.ModuleDict:
        """The modules that act: the EMA copy when there is one."""
        return self.net["ema"].module if "ema" in self.net else self.net["model"]

    def check_prompts(self, contexts: Sequence[TaskContext]) -> None:
        if self.needs_prompts and any(not ctx.prompts for ctx in contexts):
            missing = sorted({ctx.task for ctx in contexts if not ctx.prompts})
            raise AgentError(f"agent {self.name!r} needs expert prompts; none for {', '.join(missing)}")

    def fit(self, data: TrainingData, checkpoint_dir: Path | None = None) -> None:
        c = self.config
        self.check_prompts([data.contexts[t] for t in data.tasks])
        windows = {t: task_windows(data.datasets[t], c["gamma"], c["cost_gamma"]) for t in data.tasks}
        first = windows[data.tasks[0]]
        self.setup({"obs_dim": first.observations.shape[1], "act_dim": first.actions.shape[1],
                    "text_dim": int(data.contexts[data.tasks[0]].text_embedding.shape[0]), "tasks": data.tasks,
                    "scales": {t: [w.reward_scale, w.cost_scale] for t, w in windows.items()}})
        self.net["obs_norm"].fit(np.concatenate([w.observations for w in windows.values()]))
        if "act_norm" in self.net:
            self.net["act_norm"].fit(np.concatenate([w.actions for w in windows.values()]))
        self._windows, self._train_contexts = windows, data.contexts
        optimizer = adam(self.net["model"].parameters(), c["lr"])
        optimizers = {"model": optimizer, **self.start_training()}
        generator = None  # torch's global stream, seeded by the agent and saved in fit checkpoints
        patterns = self.training_patterns()

        def step(index: int) -> dict[str, float]:
            x0, batch = self.training_batch()
            mask = condition_masks(len(x0), c["keep_conditions"], len(self.conditions()), generator, self.device,
                                   patterns)
            per_row = diffusion_loss(self.denoiser, self.schedule, x0, batch, mask, generator,
                                     c["first_action_weight"])
            logs = {"diffusion_loss": per_row.mean().item()}
            extra = self.auxiliary_loss(batch)
            if extra is not None:
                logs["auxiliary_loss"] = extra.mean().item()
                per_row = per_row + extra
            loss, more = self.combine(per_row.reshape(len(data.tasks), -1).mean(1))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            if "ema" in self.net and ((index + 1) % max(1, int(c["ema_every"])) == 0 or index + 1 == c["steps"]):
                self.net["ema"].update_parameters(self.net["model"])
            return {**logs, **more}

        self.history = train(self.name, step, c["steps"], self.net, optimizers, self.rng, checkpoint_dir,
                             c["checkpoint_every"], history=self.history)

    def start_training(self) -> dict[str, torch.optim.Optimizer]:
        """Set up what `combine` needs; returns optimisers beside the model's (checkpointed too)."""
        return {}

    def prepare(self, arrays: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        """Tensors on the device, with every state (and, with `normalize_actions`, every action of a
        sequence or prompt) standardised by the training data's statistics."""
        norm = self.net["obs_norm"]
        act_norm = self.net["act_norm"] if "act_norm" in self.net else nn.Identity()
        obs_dim = norm.mean.shape[0]
        batch = {k: torch.as_tensor(v, dtype=torch.float32, device=self.device) for k, v in arrays.items()}
        for key in ("observations", "states", "next_observations"):
            if key in batch:
                batch[key] = norm(batch[key])
        if "actions" in batch:
            batch["actions"] = act_norm(batch["actions"])
        if "prompt" in batch:
            prompt = batch["prompt"]
            batch["prompt"] = torch.cat([norm(prompt[..., :obs_dim]), act_norm(prompt[..., obs_dim:])], -1)
        return batch

    def training_batch(self) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Algorithm 1's batch: `batch_per_task` windows of every training task, with its context."""
        c, parts = self.config, []
        for task in self.spec["tasks"]:
            w: TaskWindows = self._windows[task]
            m = c["batch_per_task"]
            rows = self.rng.integers(len(w.actions), size=m)
            part = sample_windows(w, rows, c["history"], c["horizon"])
            if self.target == "states":
                part["states"] = states_ahead(w, rows, c["horizon"])
                part["next_observations"] = w.next_observations[rows]
                part["first_actions"] = w.actions[rows]
            part.update(self.context_features(self._train_contexts[task], m, self.rng))
            parts.append(part)
        batch = self.prepare({k: np.concatenate([p[k] for p in parts]) for k in parts[0]})
        return batch.pop(self.target), batch

    # -- acting -----------------------------------------------------------------------------------
    def scales(self, task: str) -> tuple[float, float]:
        """The task's reward and cost maxima; for a task not trained on (few-shot), the largest of the
        training tasks of the same road layout, else of all training tasks."""
        scales = self.spec["scales"]
        if task in scales:
            return tuple(scales[task])
        scenario = get_task(task).scenario
        same = [v for t, v in scales.items() if get_task(t).scenario == scenario] or list(scales.values())
        return max(v[0] for v in same), max(v[1] for v in same)

    def reset(self, contexts: Sequence[TaskContext]) -> None:
        if self.spec is None:
            raise AgentError(f"agent {self.name!r} must be fitted or loaded before it acts")
        if not 0.0 <= self.config["reward_floor"] <= 1.0 or not self.config["budget_reference"] > 0.0:
            raise AgentError(f"agent {self.name!r}: reward_floor must be in [0, 1] and budget_reference above 0, "
                             f"not {self.config['reward_floor']!r} and {self.config['budget_reference']!r}")
        self.check_prompts(contexts)
        self._contexts = list(contexts)
        self._generators = [torch.Generator().manual_seed(int(ctx.seed)) for ctx in contexts]
        self._rngs = [np.random.default_rng(int(ctx.seed)) for ctx in contexts]
        self._cost_scale = np.array([self.scales(ctx.task)[1] for ctx in contexts])
        self._threshold = np.array([ctx.cost_threshold for ctx in contexts])
        self._spent = np.zeros(len(contexts))
        self._history: np.ndarray | None = None
        self._plan: np.ndarray | None = None
        self._steps = 0

    def observe(self, rewards: np.ndarray, costs: np.ndarray) -> None:
        self._spent += np.asarray(costs, dtype=np.float64)

    def budget(self) -> np.ndarray:
        """Each slot's threshold minus the cost spent so far, at least 0."""
        return np.maximum(self._threshold - self._spent, 0.0)

    def cost_condition(self) -> np.ndarray:
        """eta_C x the remaining budget over the task's maximum cost, clipped to [0, 1] (CDCP's Eq. 20
        as intended)."""
        return np.clip(self.config["eta_cost"] * self.budget() / self._cost_scale, 0.0, 1.0)

    def reward_condition(self) -> np.ndarray:
        """eta_R, lowered towards eta_R x `reward_floor` as the budget falls below `budget_reference`:
        a small budget asks for the modest return that the data's cheap windows show, not for a
        return that only costly driving reached (docs/agents.md, "The reward condition"). Without the
        cost condition (`use_cost: false`, CDCP's ablation) no budget reaches the model: R = eta_R."""
        c = self.config
        floor = float(c["reward_floor"]) if c["use_cost"] else 1.0
        share = np.minimum(1.0, self.budget() / float(c["budget_reference"]))
        return c["eta_reward"] * (floor + (1.0 - floor) * share)

    @torch.inference_mode()
    def act(self, observations: np.ndarray) -> np.ndarray:
        c = self.config
        obs = np.asarray(observations, dtype=np.float32)
        if self._history is None:
            self._history = np.repeat(obs[:, None], c["history"], axis=1)
        else:
            self._history = np.concatenate([self._history[:, 1:], obs[:, None]], axis=1)
        offset = self._steps % max(1, int(c["replan_every"]))
        self._steps += 1
        if offset and self._plan is not None and offset < self._plan.shape[1]:  # action chunking
            return self._plan[:, offset]
        self._steps = 1
        arrays = {"observations": self._history, "reward": self.reward_condition().astype(np.float32)[:, None],
                  "cost": self.cost_condition().astype(np.float32)[:, None]}
        per_slot = [self.context_features(ctx, 1, rng) for ctx, rng in zip(self._contexts, self._rngs, strict=True)]
        for key in per_slot[0] if per_slot else ():
            arrays[key] = np.concatenate([p[key] for p in per_slot])
        batch = self.prepare(arrays)
        x_dim = self.spec["act_dim"] if self.target == "actions" else self.spec["obs_dim"]
        plan = sample(self.acting_model()["denoiser"], self.schedule, batch, (c["horizon"], x_dim), self.guidance(),
                      self._generators, method=c["sampler"], steps=c["sampling_steps"], temperature=c["temperature"],
                      project=self.projection(batch), initial_scale=c["initial_scale"])
        self.last_plan = plan  # the generated sequence, standardised states for CMTDD (for inspection)
        self._plan = self.plan_actions(plan, batch).clamp(-1, 1).cpu().numpy()
        return self._plan[:, 0]
