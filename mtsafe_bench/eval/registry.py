"""Finding agents by name: every installed package's (entry-point group `mtsafe_bench.agents`, the
project's own `mtsafe_agents` included: the core names no plug-in package) and `module:Class` paths.
An entry point names an Agent class (registered under the entry point's name) or a module whose
import registers its agents with `@register_agent`.

A name may also stand for a configuration of another agent (`cdcp-nocost` is CDCP without its cost
condition): `register_agent("name", overrides={...})` on the same class.

A package may declare which of its modules registers which name (`declare_agents`) instead of
importing them all: a module (with torch, diffusers, ...) is then imported only when one of its
agents is used, so that a run of one agent, and an unknown name's error, do not wait for the others.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import warnings
from dataclasses import dataclass, field
from typing import Any

from mtsafe_bench.eval.agent import Agent, AgentError

ENTRY_POINT_GROUP = "mtsafe_bench.agents"


@dataclass(frozen=True)
class AgentEntry:
    name: str
    cls: type[Agent]
    overrides: dict[str, Any] = field(default_factory=dict)
    origin: str = "mtsafe-bench"

    def create(self, config: dict[str, Any] | None = None, preset: str = "quick", seed: int = 0) -> Agent:
        try:
            agent = self.cls({**self.overrides, **(config or {})}, preset=preset, seed=seed)
        except AgentError:
            raise
        except Exception as error:
            raise AgentError(f"agent {self.name!r} could not be built: {type(error).__name__}: {error}") from error
        agent.name = self.name
        return agent

    @property
    def summary(self) -> str:
        doc = (self.cls.__doc__ or "").strip().splitlines()
        return doc[0] if doc else ""


_REGISTRY: dict[str, AgentEntry] = {}
_DECLARED: dict[str, str] = {}  # agent name: the module whose import registers it (`declare_agents`)
_discovered = False


def register_agent(name: str, overrides: dict[str, Any] | None = None, origin: str = "mtsafe-bench"):
    """Class decorator: make the agent available under `name` (optionally as a configuration)."""

    def decorate(cls: type[Agent]) -> type[Agent]:
        if not (isinstance(cls, type) and issubclass(cls, Agent)):
            raise TypeError(f"@register_agent({name!r}) needs a subclass of mtsafe_bench.eval.agent.Agent, got {cls!r}")
        known = _REGISTRY.get(name)
        if known is not None and known.cls is not cls:
            raise ValueError(f"agent name {name!r} is taken by {known.cls.__module__}.{known.cls.__qualname__}")
        _REGISTRY[name] = AgentEntry(name, cls, dict(overrides or {}), origin)
        if overrides is None:
            cls.name = name
        return cls

    return decorate


def _discover() -> None:
    """Load the entry points of installed packages (the built-in agents among them), once."""
    global _discovered
    if _discovered:
        return
    _discovered = True
    for point in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:
            loaded = point.load()
        except Exception as error:  # a broken plug-in must not hide the others: said once, then skipped
            warnings.warn(f"skipping agent plug-in {point.name!r} (entry point {point.value!r}): it failed to "
                          f"import: {type(error).__name__}: {error}", stacklevel=2)
            continue
        if isinstance(loaded, type) and point.name not in _REGISTRY:
            register_agent(point.name, origin=point.dist.name if point.dist else point.value)(loaded)


def declare_agents(modules: dict[str, str]) -> None:
    """For a package's entry-point module: `{agent name: module that registers it}`, imported on
    first use of one of its names instead of at discovery."""
    _DECLARED.update(modules)


def _resolve(name: str) -> AgentEntry | None:
    """The entry of a registered or declared name (importing its module), or None if unknown."""
    if name not in _REGISTRY and name in _DECLARED:
        module = _DECLARED[name]
        try:
            importlib.import_module(module)
        except Exception as error:
            raise AgentError(f"agent {name!r}: its module {module!r} failed to import: "
                             f"{type(error).__name__}: {error}") from error
        if name not in _REGISTRY:
            raise AgentError(f"agent {name!r}: module {module!r} was declared to register it but does not")
    return _REGISTRY.get(name)


def agent_names() -> list[str]:
    """Every registered or declared agent name, without importing any agent's module."""
    _discover()
    return sorted(set(_REGISTRY) | set(_DECLARED))


def agent_identity(cls: type[Agent]) -> str:
    """What names an agent's code in results hashes: its registered name (so that moving a module
    leaves the hashes, and the published results, as they are), else its `module.Class` path."""
    _discover()
    entry = _REGISTRY.get(getattr(cls, "name", ""))
    if entry is not None and entry.cls is cls and not entry.overrides:
        return entry.name
    return f"{cls.__module__}.{cls.__qualname__}"


def available_agents() -> dict[str, AgentEntry]:
    """Every agent, each declared module imported (a listing needs every class); one that fails
    to import is skipped with a warning, as a broken plug-in is."""
    for name in agent_names():
        try:
            _resolve(name)
        except AgentError as error:
            warnings.warn(f"skipping {error}", stacklevel=2)
    return dict(sorted(_REGISTRY.items()))


def get_agent(name: str) -> AgentEntry:
    """A registered name, or `package.module:Class`."""
    if ":" in name:
        module_name, _, attr = name.partition(":")
        try:
            cls = getattr(importlib.import_module(module_name), attr)
        except (ImportError, AttributeError) as error:
            raise AgentError(f"agent {name!r}: cannot import {attr!r} from {module_name!r} ({error})") from error
        if not (isinstance(cls, type) and issubclass(cls, Agent)):
            raise AgentError(f"agent {name!r} is not a subclass of mtsafe_bench.eval.agent.Agent")
        return AgentEntry(name, cls, origin=module_name)
    _discover()
    entry = _resolve(name)
    if entry is None:
        raise AgentError(f"unknown agent {name!r}; registered: {', '.join(agent_names())} (or pass module:Class)")
    return entry
