"""The DLI behaviour model: network, training windows, training, weights I/O, the draw and rollouts (DLI-SP,
DLI-ideal, per-step predictor).

Names are imported on first use: the draw (:mod:`lurebot_sim.dli.draw`) needs no torch, and the robot's
controllers import it alone.
"""

from lurebot_sim._lazy import lazy_exports

_EXPORTS = {
    **dict.fromkeys(("DLI_DT", "TANK_RADIUS", "DLIDataset", "WindowSet", "build_dataset", "window_features"),
                    "lurebot_sim.dli.dataset"),
    **dict.fromkeys(("SHIPPED_WEIGHTS", "DLIModel", "DLIWeightsError", "default_weights_path", "load_weights",
                     "save_weights", "weights_path"), "lurebot_sim.dli.model"),
    **dict.fromkeys(("Architecture", "DLINet", "gaussian_nll", "soft_clamp"), "lurebot_sim.dli.network"),
    **dict.fromkeys(("FALLBACK_CLIP", "FALLBACK_MEAN", "FALLBACK_NONE", "sample_step"), "lurebot_sim.dli.draw"),
    **dict.fromkeys(("DLIPredictor", "Prediction", "simulate_dli_pairs", "simulate_dli_with_fish"),
                    "lurebot_sim.dli.rollout"),
    **dict.fromkeys(("TrainConfig", "TrainResult", "evaluate", "train"), "lurebot_sim.dli.training"),
}

__getattr__, __dir__, __all__ = lazy_exports("lurebot_sim.dli", _EXPORTS, globals())
