"""The online policy: one frame in, one safe twist out, and the one place it is assembled.

- :class:`OnlinePolicy` (:mod:`cchp.policy.online`): a model's stepper behind the safety filter;
- :class:`SafetyConfig`, :class:`SafetyFilter` (:mod:`cchp.policy.safety`): limits inside the policy;
- :func:`build_policy`, :func:`check_policy_inputs`, :class:`UserContext`, :func:`load_user_context`
  (:mod:`cchp.policy.assemble`): a model, the user's context and the limits, checked alike on every path.
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from cchp.policy.assemble import (
        MissingContext as MissingContext, SeveralUsers as SeveralUsers, UserContext as UserContext,
        build_policy as build_policy, check_policy_inputs as check_policy_inputs,
        load_user_context as load_user_context)
    from cchp.policy.online import OnlinePolicy as OnlinePolicy
    from cchp.policy.safety import (
        KINOVA_MAX_ANG_RAD_S as KINOVA_MAX_ANG_RAD_S, KINOVA_MAX_LIN_M_S as KINOVA_MAX_LIN_M_S,
        SafetyConfig as SafetyConfig, SafetyFilter as SafetyFilter)

if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)
