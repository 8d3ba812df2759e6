"""Synthetic benchmark data: simulated users, a handler, a virtual rig and recordings as the recorder writes them.

``collect.synth.generate.generate`` (also ``collect.generate``) writes one MCAP recording per simulated user (and, with ``keep_truth``, hands back
each cue's :class:`TruthClip`); :func:`sample_users`, :class:`UserSpec`, :class:`SimulatedUser`
(``.gesture``, ``.stream``), :class:`UserStream` and :func:`default_rig` are its parts.
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from collect.synth.clips import TruthClip as TruthClip
    from collect.synth.generate import (
        GENERATOR_VERSION as GENERATOR_VERSION, GenerateResult as GenerateResult, GeneratorConfig as GeneratorConfig)
    from collect.synth.rig import default_rig as default_rig
    from collect.synth.users import (
        SimulatedUser as SimulatedUser, UserSpec as UserSpec, UserStream as UserStream, sample_users as sample_users)

if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)
