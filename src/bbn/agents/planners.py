"""The model-based agents' planners: `bbn.world.planners`, under the agents' name for them.

The planners are world-level numerics (`bbn.world.mdp` plans with them too); this module names
them for the agents and for the tools that time them.
"""

from __future__ import annotations

from ..world.planners import MAX_ITER, PolicyIteration, compile_seconds, kernels, policy_evaluation, value_iteration

__all__ = ["MAX_ITER", "PolicyIteration", "policy_evaluation", "value_iteration", "kernels", "compile_seconds"]
