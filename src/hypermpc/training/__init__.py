"""Training: the pure jitted step (:mod:`.core`), the epoch loop (:mod:`.trainer`), and
checkpoints (:mod:`.checkpoint`)."""

from hypermpc.training.trainer import TrainConfig, TrainingDiverged, TrainResult, fit

__all__ = ["TrainConfig", "TrainResult", "TrainingDiverged", "fit"]
