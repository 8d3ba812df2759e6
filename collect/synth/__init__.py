"""Synthetic benchmark data: simulated users, a handler, a virtual rig and recordings as the recorder writes them.

``collect.synth.generate.generate`` (also ``collect.generate``) writes one MCAP recording per simulated user (and, with ``keep_truth``, hands back
each cue's :class:`TruthClip`); :func:`sample_users`, :class:`UserSpec`, :class:`SimulatedUser`
(``.gesture``, ``.stream``), :class:`UserStream` and :func:`default_rig` are its parts.
"""

from cchp.core.public import lazy_getattr

_PUBLIC = {
    "GENERATOR_VERSION": "collect.synth.generate", "GenerateResult": "collect.synth.generate",
    "GeneratorConfig": "collect.synth.generate",
    "TruthClip": "collect.synth.clips", "default_rig": "collect.synth.rig",
    "SimulatedUser": "collect.synth.users", "UserSpec": "collect.synth.users", "UserStream": "collect.synth.users",
    "sample_users": "collect.synth.users",
}
__all__ = sorted(_PUBLIC)
__getattr__ = lazy_getattr(__name__, _PUBLIC)
