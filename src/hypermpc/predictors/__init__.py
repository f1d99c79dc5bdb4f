"""Parameter predictors behind one interface (the paper's baselines, Sec. 4.1, and HyperPM)."""

from hypermpc.predictors._base import (
    Frozen,
    GRUEncoder,
    HistoryNormaliser,
    Predictor,
    trainable_filter,
)
from hypermpc.predictors.constant import ConstantPredictor
from hypermpc.predictors.hyperdynamics import HyperDynamicsPredictor
from hypermpc.predictors.hyperpm import CausalMaskedLinear, HyperPMPredictor, causal_block_mask
from hypermpc.predictors.observer import ObserverPredictor
from hypermpc.predictors.specs import (
    PAPER_REFERENCE,
    PREDICTOR_NAMES,
    HyperDynamicsConfig,
    HyperPMConfig,
    ObserverConfig,
    PredictorSpec,
    ResidualConfig,
    build_predictor,
)

__all__ = [
    "Frozen", "GRUEncoder", "HistoryNormaliser", "Predictor", "trainable_filter",
    "ConstantPredictor", "HyperDynamicsPredictor", "HyperPMPredictor", "CausalMaskedLinear",
    "causal_block_mask", "PAPER_REFERENCE", "PREDICTOR_NAMES", "HyperDynamicsConfig",
    "HyperPMConfig", "ObserverConfig", "ObserverPredictor", "PredictorSpec", "ResidualConfig",
    "build_predictor",
]
