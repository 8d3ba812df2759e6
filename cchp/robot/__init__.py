"""The robot link: twists out of the toolkit to an arm, safely.

- :mod:`cchp.robot.datagram`: the 64-byte twist datagram (:class:`TwistDatagram`, :func:`encode`,
  :func:`decode`), documented in docs/robot-link.md;
- :mod:`cchp.robot.udp`: :class:`TwistSender` and the reference :class:`TwistReceiver`, whose
  :class:`LinkGate` holds the receiver's own :class:`ReceiverLimits` (twist limits, deadman) and the
  session rule.
"""

from cchp.core.public import lazy_getattr

_PUBLIC = {
    "TwistDatagram": "cchp.robot.datagram", "decode": "cchp.robot.datagram", "encode": "cchp.robot.datagram",
    "BadDatagram": "cchp.robot.datagram", "LinkGate": "cchp.robot.udp", "ReceiverLimits": "cchp.robot.udp",
    "TwistReceiver": "cchp.robot.udp", "TwistSender": "cchp.robot.udp", "parse_udp_url": "cchp.robot.udp",
}
__all__ = sorted(_PUBLIC)
__getattr__ = lazy_getattr(__name__, _PUBLIC)
