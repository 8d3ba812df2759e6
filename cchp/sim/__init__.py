"""The Gen3 validator: kinematics, URDF, resolved-rate control, PyBullet replay, simulated study.

Modules (import from them; this ``__init__`` stays empty so ``import cchp.sim`` is cheap):

- :mod:`cchp.sim.gen3`: joint table, :func:`~cchp.sim.gen3.forward_kinematics` (DESIGN.md), Jacobian;
- :mod:`cchp.sim.urdf`: the generated URDF (capsules, optional held box);
- :mod:`cchp.sim.bullet`: :class:`~cchp.sim.bullet.Gen3Sim`, the PyBullet client (FK, self-collisions);
- :mod:`cchp.sim.control`: :class:`~cchp.sim.control.ResolvedRateController` and IK;
- :mod:`cchp.sim.replay`: twists -> arm motion; :mod:`cchp.sim.validate`: per-clip reports
  (``cchp validate``); :mod:`cchp.sim.mcap_out`, :mod:`cchp.sim.figures`: its outputs;
- :mod:`cchp.sim.study`: the simulated user study (``cchp study``), :mod:`cchp.sim.paired`: its statistics.
"""

__all__: list[str] = []
