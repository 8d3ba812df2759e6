"""The robot link: twists out of the toolkit to an arm, safely.

- :mod:`cchp.robot.datagram`: the 64-byte twist datagram (:class:`TwistDatagram`, :func:`encode`,
  :func:`decode`), documented in docs/robot-link.md;
- :mod:`cchp.robot.udp`: :class:`TwistSender` and the reference :class:`TwistReceiver`, whose
  :class:`LinkGate` holds the receiver's own :class:`ReceiverLimits` (twist limits, deadman) and the
  session rule.
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from cchp.robot.datagram import (
        BadDatagram as BadDatagram, TwistDatagram as TwistDatagram, decode as decode, encode as encode)
    from cchp.robot.udp import (
        LinkGate as LinkGate, ReceiverLimits as ReceiverLimits, TwistReceiver as TwistReceiver,
        TwistSender as TwistSender, parse_udp_url as parse_udp_url)

if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)
