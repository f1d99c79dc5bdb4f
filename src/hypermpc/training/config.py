"""Optimisation settings of a training run."""

from __future__ import annotations

from dataclasses import dataclass

from hypermpc.errors import ConfigError

__all__ = ["TrainConfig"]


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings shared by every predictor of a preset.

    Attributes:
        epochs: passes over the training windows.
        lr: AdamW learning rate (paper: 5e-4).
        weight_decay: AdamW decoupled weight decay on weight matrices.
        clip: gradient clipping threshold (reference code: global norm 5e-4).
        clip_mode: ``"global_norm"`` (default), ``"value"`` (as the paper words it), ``"none"``.
        steps_per_epoch: cap on mini-batches per epoch (None: all windows).
        val_batch: windows per validation batch.
        lr_schedule: ``"constant"`` (the paper) or ``"cosine"`` decay over all steps.
        seed: seed of initialisation, shuffling and noise.
        time_budget_s: stop after the epoch that exceeds this wall time (None: no limit).
        freeze_theta_const: hold the predictor's θ_const (HyperPM's anchor, a constant
            model's θ) at its starting values; the networks train (``improve
            --freeze-theta-const``: fine-tuning that cannot move the anchor).
    """

    epochs: int
    lr: float = 5e-4
    weight_decay: float = 0.01
    clip: float = 5e-4
    clip_mode: str = "global_norm"
    steps_per_epoch: int | None = None
    val_batch: int = 256
    lr_schedule: str = "constant"
    seed: int = 0
    time_budget_s: float | None = None
    freeze_theta_const: bool = False

    def __post_init__(self) -> None:
        if self.epochs < 1:
            raise ConfigError(f"epochs must be >= 1, got {self.epochs}")
        if not self.lr > 0:
            raise ConfigError(f"lr must be > 0, got {self.lr}")
        if self.clip_mode not in ("global_norm", "value", "none"):
            raise ConfigError(f"clip_mode must be global_norm, value or none, got {self.clip_mode}")
        if self.lr_schedule not in ("constant", "cosine"):
            raise ConfigError(f"lr_schedule must be constant or cosine, got {self.lr_schedule}")
