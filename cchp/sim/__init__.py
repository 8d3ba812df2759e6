"""The Gen3 validator: kinematics, URDF, resolved-rate control, PyBullet replay, simulated study.

Public names: :func:`cchp.sim.gen3.forward_kinematics` (DESIGN.md),
:class:`cchp.sim.control.ResolvedRateController`, :func:`cchp.sim.validate.validate_clips`
and :func:`cchp.sim.study.run_study`. Import them from their modules; this
``__init__`` stays empty so ``import cchp.sim`` is cheap.
"""

__all__: list[str] = []
