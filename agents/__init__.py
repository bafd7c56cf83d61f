"""The benchmark's agents. Importing this package declares every built-in agent by name; a module
(and torch, diffusers, transformers with it) is imported when one of its agents is first used."""

from mtsafe_bench.eval.registry import declare_agents

BUILT_IN = {
    "bc-safe": "mtsafe_agents.bc_safe",
    "cdcp": "mtsafe_agents.cdcp",
    "cdcp-nocost": "mtsafe_agents.cdcp",
    "cdcp-noprompt": "mtsafe_agents.cdcp",
    "cdcp-nogradsync": "mtsafe_agents.cdcp",
    "cmtdd": "mtsafe_agents.cmtdd",
    "cmtdiff": "mtsafe_agents.cmtdiff",
    "mtcdt": "mtsafe_agents.mtcdt",
    "mtcoptidice": "mtsafe_agents.mtcoptidice",
    "mtcpq": "mtsafe_agents.mtcpq",
    "random": "mtsafe_agents.reference",
    "behavior": "mtsafe_agents.reference",
}
declare_agents(BUILT_IN)
