"""The catalogue of the paper's experiments (Section VI): each a protocol and its (agent, config)
entries. Read by the jobs (`reproduce`) and the claims (`claims`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

TABLE_AGENTS = ("cdcp", "mtcpq", "mtcoptidice", "mtcdt", "cmtdd", "cmtdiff")
P_BETAS = (0.2, 0.4, 0.6, 0.8)


@dataclass(frozen=True)
class Experiment:
    name: str
    artefact: str  # what of the paper it reproduces
    protocol: str
    entries: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...]  # (agent, config items)


def _entries(*agents: str, **config: Any) -> tuple[tuple[str, tuple[tuple[str, Any], ...]], ...]:
    return tuple((agent, tuple(sorted(config.items()))) for agent in agents)


EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in (
    Experiment("tables", "Tables I-II: reward and cost per task at threshold 25", "standard", _entries(*TABLE_AGENTS)),
    Experiment("thresholds", "Table III: thresholds 30/25/20/0 without retraining", "thresholds",
               _entries(*TABLE_AGENTS)),
    Experiment("fewshot", "Table IV: few-shot on unseen tasks", "fewshot", _entries("cdcp", "cmtdiff")),
    Experiment("ablations", "ablation figure: evaluation curves of CDCP and its ablations", "standard",
               _entries("cdcp", "cdcp-nocost", "cdcp-noprompt", "cdcp-nogradsync")),
    Experiment("p_beta", "p_beta figure: CDCP at p_beta 0.2 / 0.4 / 0.6 / 0.8", "standard",
               tuple(e for p in P_BETAS for e in _entries("cdcp", keep_conditions=p))),
)}
