"""Synthetic benchmark data: simulated users, a handler, a virtual rig and recordings as the recorder writes them.

Public names: :func:`default_rig`, :class:`UserSpec`, :func:`sample_users`,
:class:`SimulatedUser` (``.gesture``, ``.stream``), :func:`generate`.
"""

from collect.synth.generate import GenerateResult, generate
from collect.synth.rig import default_rig
from collect.synth.users import SimulatedUser, UserSpec, UserStream, sample_users

__all__ = ["default_rig", "UserSpec", "sample_users", "SimulatedUser", "UserStream", "generate", "GenerateResult"]
