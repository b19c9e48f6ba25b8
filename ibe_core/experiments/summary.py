"""Means and t-based confidence intervals of sweep rows."""
from __future__ import annotations

import numbers

import numpy as np
import pandas as pd

from ibe_core.checks import as_scalar, show
from ibe_core.experiments.cells import METRICS

GROUP = ("env", "method", "setting", "n")
SUMMARY_COLUMNS = (*GROUP, "metric", "mean", "std", "count", "ci_half", "ci_low", "ci_high")


def t_half_width(std: np.ndarray, count: np.ndarray, level: float = 0.95) -> np.ndarray:
    """Half-width ``t_{(1+level)/2, k-1} * std / sqrt(k)`` of a t-interval; NaN when ``k < 2``.

    Parameters
    ----------
    std : ndarray
        Sample standard deviations (``ddof=1``).
    count : ndarray
        Sample sizes ``k``.
    level : float in (0, 1)
    """
    std = np.asarray(std, dtype=np.float64)
    count = np.asarray(count, dtype=np.float64)
    out = np.full(np.broadcast(std, count).shape, np.nan)
    ok = count >= 2
    from scipy import stats  # (scipy.stats costs most of a second to import: only when a summary is made)

    q = stats.t.ppf(0.5 + level / 2.0, np.where(ok, count - 1, 1.0))
    out[ok] = (q * std / np.sqrt(np.maximum(count, 1.0)))[ok]
    return out


def summarize(rows: pd.DataFrame, metrics=None, level: float = 0.95) -> pd.DataFrame:
    """Mean and ``level`` confidence interval over runs, per (env, method, setting, n, metric).

    Parameters
    ----------
    rows : pandas.DataFrame
        Output of :func:`~ibe_core.experiments.sweep` (or several concatenated).
    metrics : list of str, optional
        Columns to summarise (default: every metric column present).
    level : float in (0, 1)
        Confidence level (default 0.95).

    Returns
    -------
    pandas.DataFrame
        Long format, columns ``env, method, setting, n, metric, mean, std,
        count, ci_half, ci_low, ci_high``.  Runs where a metric is NaN ("not
        applicable", e.g. ``tv_error`` of a model-free learner) are left out;
        a group with no value is dropped.  With a single run the interval is
        undefined (``ci_*`` NaN); identical runs give a zero-width interval.
    """
    level = as_scalar(level)
    if isinstance(level, (bool, np.bool_)) or not isinstance(level, numbers.Real) or not (0.0 < level < 1.0):
        raise ValueError(f"level = {show(level)}; a confidence level must lie strictly between 0 and 1")
    _check_rows(rows)
    if metrics is None:
        metrics = [m for m in METRICS if m in rows.columns]
    elif isinstance(metrics, str):
        metrics = [metrics]
    for m in metrics:
        if m not in rows.columns:
            raise ValueError(f"Unknown metric {m!r}; allowed: {', '.join(c for c in METRICS if c in rows.columns)}")
    long = rows.melt(id_vars=list(GROUP), value_vars=list(metrics), var_name="metric").dropna(subset=["value"])
    grouped = long.groupby([*GROUP, "metric"], sort=False)["value"]
    out = grouped.agg(mean="mean", std="std", count="count").reset_index()
    out["ci_half"] = t_half_width(out["std"].to_numpy(), out["count"].to_numpy(), level)
    out["ci_low"] = out["mean"] - out["ci_half"]
    out["ci_high"] = out["mean"] + out["ci_half"]
    return out[list(SUMMARY_COLUMNS)].reset_index(drop=True)


def _check_rows(rows) -> None:
    if not isinstance(rows, pd.DataFrame):
        raise ValueError(f"rows must be a pandas DataFrame of sweep rows, got {type(rows).__name__}")
    missing = [c for c in GROUP if c not in rows.columns]
    if missing:
        raise ValueError(f"rows lacks the columns {missing}; pass the output of experiments.sweep")


def _cell(mean: float, half: float) -> str:
    if not np.isfinite(mean):
        return "–"
    digits = 3 if abs(mean) < 10 else 2
    if not np.isfinite(half):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {half:.{digits}f}"


def markdown_table(rows: pd.DataFrame, sizes=(100, 1000), metrics=("tv_error", "performance"),
                   setting: str = "nonrobust", methods=None, level: float = 0.95) -> str:
    """A markdown table per environment: ``mean ± half-width`` of metrics at chosen sizes.

    Parameters
    ----------
    rows : pandas.DataFrame
        Sweep rows.
    sizes : list of int
        Sample sizes (columns); each must be in ``rows``.
    metrics : list of str
    setting : str
    methods : list of str, optional
        Row order (default: order of appearance).
    level : float

    Returns
    -------
    str
        One ``### env`` section per environment; "–" where a metric does not apply.
    """
    from ibe_core.experiments.registry import method_info

    _check_rows(rows)
    rows = rows[rows["setting"] == setting]
    if rows.empty:
        raise ValueError(f"rows hold no cells of setting {setting!r}")
    for n in sizes:
        if n not in set(rows["n"]):
            raise ValueError(f"sample size {n} is not in the rows; available: {sorted(set(rows['n']))}")
    table = summarize(rows[rows["n"].isin(list(sizes))], metrics=list(metrics), level=level)
    methods = list(dict.fromkeys(rows["method"])) if methods is None else list(methods)
    out = []
    for env in dict.fromkeys(rows["env"]):
        t = table[table["env"] == env].set_index(["method", "metric", "n"])
        head = ["method"] + [f"{m} (n={n})" for m in metrics for n in sizes]
        lines = [f"### {env}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for method in methods:
            cells = []
            for m in metrics:
                for n in sizes:
                    key = (method, m, n)
                    cells.append(_cell(t.loc[key, "mean"], t.loc[key, "ci_half"]) if key in t.index else "–")
            lines.append("| " + " | ".join([method_info(method).label, *cells]) + " |")
        out.append("\n".join(lines))
    return "\n\n".join(out) + "\n"
