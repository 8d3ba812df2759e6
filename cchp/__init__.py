"""CCHP: the model, baselines, training, evaluation, online policy and Gen3 validator.

This ``__init__`` stays light (no torch import) so that other stages can use
:mod:`cchp.core.errors` and :mod:`cchp.core.console` cheaply. Import the heavy parts
from their modules (``cchp.model``, ``cchp.policy``, ``cchp.sim.gen3``).
"""

__all__: list[str] = []
