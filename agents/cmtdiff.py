"""CMTDiff: MTDiff's planner (He et al., NeurIPS 2023) made safe with a cost condition, as in the
CDCP paper's baseline: a GPT-2 diffusion model of the next h actions conditioned on the last
states and on expert trajectory prompts of the task (no task ID, no text), with classifier-free
guidance on the return and cost conditions together.

Against CDCP it differs only in configuration: no text token, no gradient loss synchronization
(plain mean of the task losses), and the usual guidance w eps(R, C) + (1 - w) eps(none), trained
with all-or-none condition dropout.
"""

from __future__ import annotations

from mtsafe_agents.common.planner import PLANNER_EVAL_KEYS, DiffusionPlanner, PlannerConfig, planner_presets
from mtsafe_bench.eval.registry import register_agent

# paper: MTDiff's published K = 200 and 0.25 condition dropout; the backbone and widths of the CDCP
# paper's table (MTDiff's own GPT-2 is of the same size class), prompts of chi = 20 pairs
PAPER = PlannerConfig(use_text=False, keep_conditions=0.75, guidance_scale=1.2)


@register_agent("cmtdiff")
class CMTDiffAgent(DiffusionPlanner):
    """MTDiff planner + cost condition: action sequences from prompts and states, CFG on (R, C)."""

    EVAL_KEYS = PLANNER_EVAL_KEYS
    PRESETS = planner_presets(PAPER)  # cpu and smaller: the sizes CDCP has at the same preset
