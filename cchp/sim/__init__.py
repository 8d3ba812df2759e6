"""The Gen3 validator: kinematics, URDF, resolved-rate control, PyBullet replay, simulated study.

Modules: :mod:`cchp.sim.gen3` (joint table, :func:`forward_kinematics`, Jacobian), :mod:`cchp.sim.urdf`
(the generated URDF), :mod:`cchp.sim.bullet` (:class:`Gen3Sim`, the PyBullet client),
:mod:`cchp.sim.control` (:class:`ResolvedRateController`, IK), :mod:`cchp.sim.replay` (twists -> arm
motion), :mod:`cchp.sim.validate` (``cchp validate``), :mod:`cchp.sim.mcap_out` and
:mod:`cchp.sim.figures` (its outputs), :mod:`cchp.sim.study` (``cchp study``) and :mod:`cchp.sim.paired`
(its statistics).
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from cchp.sim import gen3 as gen3
    from cchp.sim.bullet import Gen3Sim as Gen3Sim
    from cchp.sim.control import ControllerConfig as ControllerConfig, ResolvedRateController as ResolvedRateController
    from cchp.sim.gen3 import forward_kinematics as forward_kinematics
    from cchp.sim.study import StudyConfig as StudyConfig, run_study as run_study
    from cchp.sim.validate import ValidateConfig as ValidateConfig, validate_clips as validate_clips

if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)
