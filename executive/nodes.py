"""The registry of every node type handloop's task trees may use."""

from __future__ import annotations

from executive.conditions import condition_models
from executive.observe import observe_models
from executive.registry import Registry
from executive.steps import step_models


def default_registry() -> Registry:
    """Built-in controls and decorators (BehaviorTree.CPP v4), the ten steps, the conditions, Observe."""
    from executive.trees.builtins import builtin_models

    reg = Registry()
    for m in [*builtin_models(), *step_models(), *condition_models(), *observe_models()]:
        reg.add(m)
    return reg
