"""``cchp live``: camera frames -> 3D hand -> online policy -> safety filter -> robot, in one process at the
camera rate, everything recorded (docs/live.md).

- :func:`run_live`, :class:`LiveConfig`, :class:`LiveSummary` (:mod:`cchp.live.session`): one session;
- :class:`LiveLoop` (:mod:`cchp.live.loop`): the per-pair step; :class:`RobotLink` (:mod:`cchp.live.link`)
  and :class:`Watchdog` (:mod:`cchp.live.watchdog`): every twist through one gate, stopped on any fault;
- the robots (:mod:`cchp.live.backends`): :class:`RobotBackend`, :class:`SimRobot`, :class:`UdpRobot`,
  :class:`RobotError`; the page of the simulated one, :class:`LiveView` (:mod:`cchp.live.sim_page`);
- the faults (:mod:`cchp.live.faults`): :data:`FAULTS`, :class:`Fault`, :class:`LiveFault`;
- the status line and ``--json`` events: :class:`LiveStatus` (:mod:`cchp.live.status`).
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from cchp.live.backends import (
        RobotBackend as RobotBackend, RobotError as RobotError, SimRobot as SimRobot, UdpRobot as UdpRobot)
    from cchp.live.faults import FAULTS as FAULTS, Fault as Fault, LiveFault as LiveFault
    from cchp.live.link import RobotLink as RobotLink
    from cchp.live.loop import LiveLoop as LiveLoop
    from cchp.live.session import LiveConfig as LiveConfig, LiveSummary as LiveSummary, run_live as run_live
    from cchp.live.status import LiveStatus as LiveStatus
    from cchp.live.sim_page import LiveView as LiveView
    from cchp.live.watchdog import Watchdog as Watchdog

if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)
