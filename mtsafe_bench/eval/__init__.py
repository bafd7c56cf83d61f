"""Evaluation: the agent interface and what an agent is handed (task contexts, training data), the
agent registry, the protocols, task texts, batched evaluation, results files, model selection and
the runner that trains and evaluates an agent under a protocol. It imports the simulator, the
datasets and `common`, never the reporting or the experiments."""
