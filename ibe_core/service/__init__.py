"""What the dashboard pages call: pure entry points with hashable arguments.

Every function here takes plain, hashable arguments — an environment name,
its parameters as a tuple of ``(name, value)`` items (:func:`params_key`), a
seed, a sample budget, a method name, radii — and returns plain arrays,
dicts and DataFrames.  Nothing here imports Streamlit: the app wraps these
functions in ``st.cache_data`` (``ui/cache.py``), and scripts or
notebooks can call them directly, as ``service.X`` for every name below.

One module per page family:

- :mod:`.params`           -- hashable parameters, the problem they build, page-level checks,
  the pages' target sample;
- :mod:`.environment`      -- environments, maps, state labels, the Environment page;
- :mod:`.side_information` -- side information of one kind on one pair;
- :mod:`.estimation`       -- TV error vs n (Fig. 2), Cramér–Rao (Thm 3), FIM trace (Fig. 11);
- :mod:`.policy`           -- plug-in policies, robust training and evaluation (Policy, Robust pages);
- :mod:`.experiments`      -- the paper's sweep figures and the studies for one environment, a
  steerable sweep (cell cache, progress with an ETA);
- :mod:`.uploads`          -- a visitor's uploaded problem and target transitions, by digest;
- :mod:`.downloads`        -- the files the pages offer (problem, transitions, estimate, policy).

Conventions
-----------
- The target sample of the Side-information, Policy and Robust pages is
  ``sampling.sample_counts(Pt, n, default_rng(seed))``
  (:func:`target_counts`): the same ``(env, params, n, seed)`` gives the same
  counts on each of them.  The curves of the Estimation and Experiments pages
  are sweep rows, whose cell ``(n, run)`` draws its own sample from the seed,
  the same on both pages.
- Target performance of a policy is the state average of its value on the
  true target, ``(1/S) Σ_s V^π(s)``; robust performance uses the TV ball of
  radius R around the true target (paper, Section 5).
- Invalid input raises ``ValueError`` (from the core, or from the checks here)
  with a message that the app shows as is.
"""
from __future__ import annotations

from ibe_core.experiments.figures import FIM_MEAN_BOUND, FIM_SECOND_MOMENT_BOUND
from ibe_core.service.downloads import (
    estimate_file,
    policy_file,
    problem_file,
    table_csv,
    target_transitions,
    transitions_file,
    transitions_from_counts,
)
from ibe_core.service.environment import (
    SLICE_NOTES,
    action_names,
    cell_meanings,
    env_names,
    env_title,
    environment_view,
    format_map,
    is_grid,
    is_physics,
    kernel_rows,
    parse_map,
    slice_names,
    state_labels,
)
from ibe_core.service.estimation import (
    FIM_FIGURE,
    PAIR_SIZES,
    TV_COLUMNS,
    TV_REFERENCE,
    cramer_rao_view,
    fim_view,
    pair_convergence,
    tv_error_runs,
    tv_error_size,
    warm_up,
)
from ibe_core.service.experiments import (
    SweepProgress,
    cell_count,
    figure_methods,
    figure_spec,
    is_study,
    nearest_figures,
    paper_figures,
    sweep_cells,
    sweep_figures,
    sweep_limits,
    sweep_methods,
    sweep_rows,
    sweep_size,
    sweep_total,
    unfinished_sizes,
)
from ibe_core.service.params import (
    ESTIMATORS,
    MAX_BUDGET,
    MAX_RUNS,
    MAX_SIZES,
    Params,
    Progress,
    check_budget,
    check_sizes,
    default_params,
    method_color,
    method_label,
    params_key,
    problem,
    sweep_env,
    target_counts,
)
from ibe_core.service.policy import (
    DRO,
    OVER_CONSERVATIVE,
    TARGET_OPTIMAL,
    estimate,
    estimates,
    policy_view,
    robust_evaluation,
    robust_training,
    robust_view,
    rollout_view,
)
from ibe_core.service.side_information import (
    ALL_FEATURES,
    KIND_LABELS,
    ONE_HOT,
    SIDE_INFO_MODES,
    build_side_info,
    feature_maps,
    feature_matrix,
    side_info_view,
)
from ibe_core.service.uploads import (
    UPLOADED,
    problem_params,
    register_problem,
    register_transitions,
    with_transitions,
)

__all__ = [
    "ALL_FEATURES",
    "DRO",
    "ESTIMATORS",
    "FIM_FIGURE",
    "FIM_MEAN_BOUND",
    "FIM_SECOND_MOMENT_BOUND",
    "KIND_LABELS",
    "MAX_BUDGET",
    "MAX_RUNS",
    "MAX_SIZES",
    "ONE_HOT",
    "OVER_CONSERVATIVE",
    "PAIR_SIZES",
    "Params",
    "Progress",
    "SIDE_INFO_MODES",
    "SLICE_NOTES",
    "TARGET_OPTIMAL",
    "TV_COLUMNS",
    "TV_REFERENCE",
    "UPLOADED",
    "SweepProgress",
    "action_names",
    "build_side_info",
    "cell_count",
    "cell_meanings",
    "check_budget",
    "check_sizes",
    "cramer_rao_view",
    "default_params",
    "env_names",
    "env_title",
    "environment_view",
    "estimate",
    "estimate_file",
    "estimates",
    "feature_maps",
    "feature_matrix",
    "figure_methods",
    "figure_spec",
    "fim_view",
    "format_map",
    "is_grid",
    "is_physics",
    "is_study", "nearest_figures", "paper_figures",
    "kernel_rows",
    "method_color",
    "method_label",
    "pair_convergence",
    "params_key",
    "parse_map",
    "policy_file",
    "policy_view",
    "problem",
    "problem_file",
    "problem_params",
    "register_problem",
    "register_transitions",
    "robust_evaluation",
    "robust_training",
    "robust_view",
    "rollout_view",
    "side_info_view",
    "slice_names",
    "state_labels",
    "sweep_cells",
    "sweep_env",
    "sweep_figures",
    "sweep_limits",
    "sweep_methods",
    "sweep_rows",
    "sweep_size",
    "sweep_total",
    "table_csv",
    "target_counts",
    "target_transitions",
    "transitions_file",
    "transitions_from_counts",
    "tv_error_runs",
    "tv_error_size",
    "unfinished_sizes",
    "warm_up",
    "with_transitions",
]
