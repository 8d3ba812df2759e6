"""The models: CCHP and RANP, the baselines (motion cloning, LSTM), the one decoder step, the online kernel, the registry.

Public names (loaded on first use, so that ``import cchp.model`` stays light):

- :func:`CCHP`, :func:`RANP`, :class:`NetTwistModel`, :func:`check_context`, :func:`context_batch`
  (``cchp.model.twist``: the networks behind the model contract);
- :class:`CCHPConfig`, :class:`LSTMConfig` (``cchp.model.configs``);
- :class:`CCHPNet`, :class:`Encoded`, :func:`gaussian_kl` (``cchp.model.net``: the torch module);
- :class:`StepWeights`, :func:`decoder_loop`, :func:`fed_twists` (``cchp.model.decoder_step``: the decoder step,
  written once);
- :class:`NetStepper` (``cchp.model.online_stepper``: the numpy online kernel);
- :class:`MotionCloning`, :class:`MotionCloningParams` (``cchp.model.motion_cloning``);
  :class:`LSTMTwistModel` (``cchp.model.lstm``);
- :data:`REGISTRY`, :data:`ROWS`, :data:`ARCHITECTURES`, :data:`MAIN_MODEL`, :class:`ModelSpec`,
  :func:`model_spec`, :func:`row_label`, :func:`row_for` (``cchp.model.registry``: every model name);
- :func:`setting`, :class:`Setting`, :func:`settings_of`, :func:`coerce`, :func:`parse_text`,
  :func:`plain`, :func:`from_plain`, :func:`type_name` (``cchp.model.settings``: config fields declared once).
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from cchp.model.configs import CCHPConfig as CCHPConfig, LSTMConfig as LSTMConfig
    from cchp.model.lstm import LSTMTwistModel as LSTMTwistModel
    from cchp.model.motion_cloning import MotionCloning as MotionCloning, MotionCloningParams as MotionCloningParams
    from cchp.model.net import CCHPNet as CCHPNet, Encoded as Encoded, gaussian_kl as gaussian_kl
    from cchp.model.registry import (
        ARCHITECTURES as ARCHITECTURES, MAIN_MODEL as MAIN_MODEL, ModelSpec as ModelSpec, REGISTRY as REGISTRY,
        ROWS as ROWS, model_spec as model_spec, row_for as row_for, row_label as row_label)
    from cchp.model.settings import (
        Setting as Setting, coerce as coerce, from_plain as from_plain, parse_text as parse_text, plain as plain,
        setting as setting, settings_of as settings_of, type_name as type_name)
    from cchp.model.decoder_step import StepWeights as StepWeights, decoder_loop as decoder_loop, fed_twists as fed_twists
    from cchp.model.online_stepper import NetStepper as NetStepper
    from cchp.model.twist import (
        CCHP as CCHP, NetTwistModel as NetTwistModel, RANP as RANP, check_context as check_context,
        context_batch as context_batch)

if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)
