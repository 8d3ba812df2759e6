"""The model configs: sizes and wiring of CCHP / RANP and of the LSTM baseline (no torch here).

Each field is declared once (:func:`cchp.model.settings.setting`), with the
help line that ``cchp train --list-settings`` shows; ``--set model.NAME=VALUE``
and recipes reach every field. Widths are counts of units, ``min_std`` is in
normalised twist units (twists divided by their train RMS), steps are frames
at the data set's rate (30 Hz).
"""

from __future__ import annotations

from dataclasses import dataclass

from cchp.core.errors import DataError
from cchp.features.hand import N_FEATURES
from cchp.model.settings import from_plain, plain, setting


@dataclass(frozen=True)
class CCHPConfig:
    """Sizes and wiring of CCHP (``autoregressive=False`` gives RANP); docs/model.md explains each choice."""

    n_features: int = setting(N_FEATURES, "input features per frame (cchp.features: 198 for hand-v2)")
    d_y: int = setting(6, "twist dimensions (vx, vy, vz, wx, wy, wz)")
    hidden: int = setting(128, "LSTM hidden size H (the encoder/decoder state h)")
    d_z: int = setting(32, "latent size D_z")
    f_hand: tuple[int, ...] = setting((128, 64, 32), "widths of f_hand, the MLP on [features, h] before the LSTM")
    f_phi: tuple[int, ...] = setting((128, 128, 128, 128), "widths of f_phi, the MLP on the mean [h, y] giving q(z)")
    f_y: tuple[int, ...] = setting((128, 64), "hidden widths of each of the six twist heads f_y")
    key_dim: int | None = setting(32, "attention key width (null: the paper's literal keys h, 128 wide)")
    autoregressive: bool = setting(True, "feed the previous twist back (true: CCHP; false: RANP)")
    min_std: float = setting(0.01, "floor of the predicted standard deviation (normalised units)")
    kl_weight: float = setting(1.0, "weight of KL(q(z|C,T) || q(z|C)) in the loss")
    ridge_dim: int | None = setting(64, "width of the context ridge read-out's features (null: off, the paper's "
                                        "wiring)")
    ridge_in: int = setting(32, "per-frame projection of the ridge features before its causal convolution")
    ridge_taps: int = setting(9, "frames the ridge features read (t, t - stride, ...)")
    ridge_stride: int = setting(3, "frames between the ridge taps (9 taps x 3 = 0.8 s at 30 Hz)")
    ridge_lambda: float = setting(1.0, "initial ridge strength lambda (learned)")
    ridge_prior: bool = setting(True, "shrink each context's ridge map towards a learned map W0 (false: towards "
                                      "zero)")
    ridge_residual: bool = setting(True, "the heads' mean is a correction added to the ridge read-out (false: "
                                         "the heads read it as an input only)")
    ridge_ref_steps: float | None = setting(None, "context steps the ridge prior is worth (null: the same weight "
                                                  "against any context; cchp train sets the training "
                                                  "contexts' typical length unless this is set)")

    def __post_init__(self) -> None:
        sizes = (self.n_features, self.d_y, self.hidden, self.d_z, *self.f_hand, *self.f_phi, *self.f_y)
        if any(int(s) != s or s < 1 for s in sizes):
            raise DataError(f"CCHP sizes must be positive integers, got {sizes}")
        if not (self.f_hand and self.f_phi and self.f_y):
            raise DataError("f_hand, f_phi and f_y need at least one layer each")
        if self.key_dim is not None and self.key_dim < 1:
            raise DataError("key_dim must be None or a positive integer")
        if not (0 < self.min_std < 1) or self.kl_weight < 0:
            raise DataError("min_std must be in (0, 1) and kl_weight >= 0")
        if self.ridge_dim is not None and (self.ridge_dim < 1 or self.ridge_in < 1 or self.ridge_taps < 1
                                           or self.ridge_stride < 1 or not self.ridge_lambda > 0):
            raise DataError("ridge_dim must be None or >= 1, ridge_in, ridge_taps and ridge_stride >= 1, "
                            "ridge_lambda > 0")
        if self.ridge_ref_steps is not None and not self.ridge_ref_steps > 0:
            raise DataError("ridge_ref_steps must be None or > 0 steps")
        object.__setattr__(self, "f_hand", tuple(self.f_hand))
        object.__setattr__(self, "f_phi", tuple(self.f_phi))
        object.__setattr__(self, "f_y", tuple(self.f_y))

    def to_dict(self) -> dict:
        """Every field as plain JSON data (tuples as lists): the ``config`` of a checkpoint."""
        return plain(self)

    @classmethod
    def from_dict(cls, d: dict) -> "CCHPConfig":
        """The inverse of :meth:`to_dict`: every field must be present (a checkpoint written before a field
        existed is completed by its migration, :mod:`cchp.checkpoint.migrations`)."""
        return from_plain(cls, d, "CCHP config")

    @property
    def n_read(self) -> int:
        """Width of the context read-outs the heads take: attention's r, plus the ridge's when on."""
        return self.d_y * (2 if self.ridge_dim else 1)

    @property
    def ridge_width(self) -> int:
        """Ridge features per frame before the trailing 1 (``ridge_dim``; 0 when off)."""
        return self.ridge_dim or 0

    @property
    def ridge_reach(self) -> int:
        """Frames of history the ridge features see (the current one included)."""
        return (self.ridge_taps - 1) * self.ridge_stride + 1


@dataclass(frozen=True)
class LSTMConfig:
    """The context-free LSTM baseline: features -> ``layers`` x LSTM(``hidden``) -> MLP ``head`` -> mean, std."""

    n_features: int = setting(N_FEATURES, "input features per frame (cchp.features: 198 for hand-v2)")
    d_y: int = setting(6, "twist dimensions (vx, vy, vz, wx, wy, wz)")
    hidden: int = setting(128, "hidden size of each LSTM layer")
    layers: int = setting(2, "stacked LSTM layers")
    head: tuple[int, ...] = setting((64,), "hidden widths of the MLP after the LSTM")
    min_std: float = setting(0.01, "floor of the predicted standard deviation (normalised units)")

    def __post_init__(self) -> None:
        if min(self.n_features, self.d_y, self.hidden, self.layers, *self.head) < 1:
            raise DataError("LSTM sizes must be positive")
        if not 0 < self.min_std < 1:
            raise DataError("min_std must be in (0, 1)")
        object.__setattr__(self, "head", tuple(self.head))

    def to_dict(self) -> dict:
        """Every field as plain JSON data: the ``config`` of a checkpoint."""
        return plain(self)

    @classmethod
    def from_dict(cls, d: dict) -> "LSTMConfig":
        """The inverse of :meth:`to_dict` (every field present)."""
        return from_plain(cls, d, "LSTM config")
