"""The measuring instrument: observables, correlation functions, Hellinger distances with bootstrap
errors, floors (the null distribution at the compared sizes), split-half baselines, figures and the Markdown report. Works on trajectories alone."""

from __future__ import annotations

from lurebot_sim._lazy import lazy_exports
from lurebot_sim.analysis.compare import (
    ALPHA,
    N_BOOT,
    N_PERM,
    OBS_KEYS,
    Comparison,
    Floor,
    HellingerMatrix,
    SplitHalf,
    as_set,
    bootstrap_weights,
    compare,
    hellinger,
    hellinger_matrix,
    matrix_rows,
    observable_keys,
    permutation_floor,
    split_half,
    summary_rows,
    unit_duration,
    write_csv,
)
from lurebot_sim.analysis.observables import (
    ANALYSIS_DT,
    CORRELATIONS,
    GROUP_KEYS,
    GROUP_OBSERVABLES,
    MAX_LAG,
    OBSERVABLES,
    PAIR_KEYS,
    EpisodeObservables,
    Observable,
    ObservableSet,
    analysed_agents,
    cut_into_blocks,
    episode_observables,
    group_series,
    kinematics,
    nearest_neighbours,
    pair_angles,
    split_episode,
    wrap_angle,
)
from lurebot_sim.analysis.wall import wall_contact

# The report pulls in matplotlib; load it only when asked for.
_EXPORTS = {"write_report": "lurebot_sim.analysis.report", "Section": "lurebot_sim.analysis.report",
         "Report": "lurebot_sim.analysis.report", "plot_pdfs": "lurebot_sim.analysis.plots",
         "plot_correlations": "lurebot_sim.analysis.plots", "plot_hellinger_matrix": "lurebot_sim.analysis.plots",
         "plot_hellinger_bars": "lurebot_sim.analysis.plots"}

__all__ = [
    "ALPHA", "ANALYSIS_DT", "CORRELATIONS", "GROUP_KEYS", "GROUP_OBSERVABLES", "MAX_LAG", "N_BOOT", "N_PERM",
    "OBSERVABLES", "OBS_KEYS", "PAIR_KEYS", "group_series", "nearest_neighbours", "observable_keys",
    "Comparison", "EpisodeObservables", "Floor", "HellingerMatrix", "Observable", "ObservableSet", "SplitHalf",
    "analysed_agents", "as_set", "bootstrap_weights", "compare", "cut_into_blocks", "episode_observables",
    "hellinger", "hellinger_matrix", "kinematics", "matrix_rows", "pair_angles", "permutation_floor",
    "split_episode", "split_half", "summary_rows", "unit_duration", "wall_contact", "wrap_angle", "write_csv",
    *_EXPORTS,
]


__getattr__, _, _ = lazy_exports("lurebot_sim.analysis", _EXPORTS, globals())
