"""The models: CCHP and RANP, the baselines (motion cloning, LSTM), the one decoder step, the online kernel, the registry.

Public names (loaded on first use, so that ``import cchp.model`` stays light):

- :func:`CCHP`, :func:`RANP`, :class:`NetTwistModel`, :func:`check_context`, :func:`context_batch`
  (``cchp.model.twist``: the networks behind the model contract);
- :class:`CCHPConfig`, :class:`LSTMConfig` (``cchp.model.configs``);
- :class:`CCHPNet`, :class:`Encoded`, :func:`gaussian_kl` (``cchp.model.net``: the torch module);
- :class:`StepWeights`, :func:`decoder_loop`, :func:`fed_twists` (``cchp.model.step``: the decoder step,
  written once);
- :class:`NetStepper` (``cchp.model.stepper``: the numpy online kernel);
- :class:`MotionCloning`, :class:`MotionCloningParams` (``cchp.model.motion_cloning``);
  :class:`LSTMTwistModel` (``cchp.model.lstm``);
- :data:`REGISTRY`, :data:`ROWS`, :data:`ARCHITECTURES`, :data:`MAIN_MODEL`, :class:`ModelSpec`,
  :func:`model_spec`, :func:`row_label`, :func:`row_for` (``cchp.model.registry``: every model name);
- :func:`setting`, :class:`Setting`, :func:`settings_of`, :func:`coerce`, :func:`parse_text`,
  :func:`plain`, :func:`from_plain`, :func:`type_name` (``cchp.model.settings``: config fields declared once).
"""

from cchp.core.public import lazy_getattr

_PUBLIC = {
    "CCHP": "cchp.model.twist", "RANP": "cchp.model.twist", "NetTwistModel": "cchp.model.twist",
    "check_context": "cchp.model.twist", "context_batch": "cchp.model.twist",
    "CCHPConfig": "cchp.model.configs", "LSTMConfig": "cchp.model.configs",
    "CCHPNet": "cchp.model.net", "Encoded": "cchp.model.net", "gaussian_kl": "cchp.model.net",
    "StepWeights": "cchp.model.step", "decoder_loop": "cchp.model.step", "fed_twists": "cchp.model.step",
    "NetStepper": "cchp.model.stepper",
    "MotionCloning": "cchp.model.motion_cloning", "MotionCloningParams": "cchp.model.motion_cloning",
    "LSTMTwistModel": "cchp.model.lstm",
    "REGISTRY": "cchp.model.registry", "ROWS": "cchp.model.registry", "ARCHITECTURES": "cchp.model.registry",
    "MAIN_MODEL": "cchp.model.registry", "ModelSpec": "cchp.model.registry", "model_spec": "cchp.model.registry",
    "row_label": "cchp.model.registry", "row_for": "cchp.model.registry",
    "setting": "cchp.model.settings", "Setting": "cchp.model.settings", "settings_of": "cchp.model.settings",
    "coerce": "cchp.model.settings", "parse_text": "cchp.model.settings", "plain": "cchp.model.settings",
    "from_plain": "cchp.model.settings", "type_name": "cchp.model.settings",
}
__all__ = sorted(_PUBLIC)
__getattr__ = lazy_getattr(__name__, _PUBLIC)
