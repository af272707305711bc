"""The registry of every node type handloop's task trees may use."""

from __future__ import annotations

from handloop.executive.conditions import condition_models
from handloop.executive.object_loop import object_loop_models
from handloop.executive.observe import observe_models
from handloop.executive.recovery import recovery_models
from handloop.executive.registry import Registry
from handloop.executive.steps import step_models


def default_registry() -> Registry:
    """Built-in controls and decorators (BehaviorTree.CPP v4), the ten steps, the conditions, Observe,
    the object loop's nodes and its recovery."""
    from handloop.executive.trees.builtins import builtin_models

    reg = Registry()
    for m in [*builtin_models(), *step_models(), *condition_models(), *observe_models(), *object_loop_models(),
              *recovery_models()]:
        reg.add(m)
    return reg
