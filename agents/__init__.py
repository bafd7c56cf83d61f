"""The benchmark's agents. Importing this package registers every built-in agent."""

from mtsafe_agents import bc_safe, cdcp, cmtdd, cmtdiff, mtcdt, mtcoptidice, mtcpq, reference  # noqa: F401 - imported for their @register_agent side effects
