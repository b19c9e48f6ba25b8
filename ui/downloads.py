"""Download buttons: the files are built by ``ibe_core.service.downloads`` only when the visitor clicks.

Each button is given a function of no arguments (Streamlit calls it on the
click, outside the page run), so drawing a page builds no file.
"""
from __future__ import annotations

import functools

import streamlit as st

from ibe_core import service


def problem_and_sample(cfg) -> None:
    """Environment page: the current problem (``.npz``) and the pages' target transitions (CSV)."""
    c1, c2 = st.columns(2)
    c1.download_button("Download this problem (.npz)", functools.partial(service.problem_file, cfg.env, cfg.params),
                       file_name=f"{_stem(cfg.env)}.npz", mime="application/octet-stream", key="dl_problem",
                       on_click="ignore", help="Read it back with ibe_core.io.load_problem, or upload it here.")
    c2.download_button(f"Download the target transitions (CSV, n = {cfg.n})",
                       functools.partial(service.transitions_file, cfg.env, cfg.params, cfg.n, cfg.seed),
                       file_name=f"{_stem(cfg.env)}_transitions_n{cfg.n}_seed{cfg.seed}.csv", mime="text/csv",
                       key="dl_transitions", on_click="ignore",
                       help="The target sample every page uses (s,a,s_next); ibe_core.io.load_transitions reads it.")


def estimate_and_policy(cfg, method: str) -> None:
    """Policy page: the chosen estimator's kernel (``.npz``) and its plug-in policy (CSV)."""
    stem = f"{_stem(cfg.env)}_{method}_n{cfg.n}_seed{cfg.seed}"
    c1, c2 = st.columns(2)
    c1.download_button(f"Download the estimate P̂ of {service.method_label(method)} (.npz)",
                       functools.partial(service.estimate_file, cfg.env, cfg.params, cfg.n, cfg.seed, method),
                       file_name=f"{stem}_estimate.npz", mime="application/octet-stream", key="dl_estimate",
                       on_click="ignore", help="Arrays P_hat (S x A x S), method and counts (the sample it saw).")
    c2.download_button("Download its policy (CSV)",
                       functools.partial(service.policy_file, cfg.env, cfg.params, cfg.n, cfg.seed, method),
                       file_name=f"{stem}_policy.csv", mime="text/csv", key="dl_policy", on_click="ignore",
                       help="One line per state: state, action and their names (planned on the estimate).")


def _stem(env: str) -> str:
    return "uploaded_problem" if env == service.UPLOADED else env
