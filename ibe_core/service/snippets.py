"""Every view as code: the Python that prints the numbers a dashboard page shows.

:func:`snippet` writes one self-contained script per page from the page's
current settings: the imports, the environment and its parameters, the
sample budget and seed, the page's own controls, then the same service call
the page makes and one ``print`` per number the page shows, labelled and
formatted as the page labels and formats it.  The recipes below are data
(one per page); the script around them is written once.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from ibe_core.service.params import Params
from ibe_core.service.uploads import UPLOADED, split_transitions


@dataclass(frozen=True)
class Recipe:
    """A page's part of a snippet: the controls it reads (in order) and the code that prints its numbers."""

    title: str
    controls: tuple[str, ...]
    body: str
    imports: str = ""  # beyond ``from ibe_core import service``


RECIPES: dict[str, Recipe] = {
    "environment": Recipe("Environment", (), """\
view = service.environment_view(env, params)
print(f"states |S|: {view['n_states']}")
print(f"actions |A|: {view['n_actions']}")
print(f"discount γ: {view['gamma']:.3g}")
print(f"mean TV(Ps, Pt): {view['mean_tv']:.3f}")
print(f"rewards: {view['reward_min']:g} … {view['reward_max']:g}")
"""),
    "side_information": Recipe("Side information", ("kind", "feature_map", "mode", "amount", "s", "a"), """\
res = service.side_info_view(env, params, kind, feature_map, mode, amount, n, seed, s, a)
print(f"true target inside the set?: {'yes' if res['inside'] else 'no'}")
print(f"samples of this pair: {res['pair_samples']}")
print(f"TV to target, vanilla: {res['tv_vanilla']:.3f}")
print(f"TV to target, constrained: {res['tv_constrained']:.3f}")
"""),
    "estimation": Recipe("Estimation", ("methods", "sizes", "runs", "fim_sizes", "mean_bound", "pair_method", "s",
                                         "a", "pair_n"), """\
rows = service.tv_error_runs(env, params, methods, sizes, runs, seed)
print(rows.groupby(["method", "n"])["tv_error"].mean().unstack().round(4))  # the curves' means
fim = service.fim_view(fim_sizes, mean_bound)
print(f"information gained from the prior: × {fim['gain']:.2f}")
# one pair's estimate from its first pair_n draws (the scrubber)
pair = service.pair_convergence(env, params, pair_method, s, a, seed)
k = list(pair["sizes"]).index(pair_n)
print(f"TV to the target, {service.method_label(pair_method)}: {pair['tv'][pair_method][k]:.3f}")
print(f"TV to the target, vanilla: {pair['tv']['vanilla'][k]:.3f}")
print(f"TV of the source row (no samples): {pair['tv_source']:.3f}")
"""),
    "policy": Recipe("Policy", ("method", "plan", "start", "steps", "episode_seed"), """\
view = service.policy_view(env, params, method, n, seed)
for label, panel in view["panels"].items():
    print(f"{label}: {panel['performance']:.3f}")
print(f"same action as optimal: {100 * view['agreement']:.0f} %")
# one episode of plan number `plan`, in the source and in the target, with the same draws
walk = service.rollout_view(env, params, list(view["panels"].values())[plan]["policy"], start, steps, episode_seed)
source, target = walk["episodes"]["source"]["total"], walk["episodes"]["target"]["total"]
print(f"reward collected in the source: {number(source, '.2f')}")
print(f"… in the target: {number(target, '.2f')}")
print(f"the walks part at step: {'never' if walk['parted'] is None else walk['parted']}")
""", imports="from ibe_core.figures.text import number"),
    "planning": Recipe("Planning", ("kernel", "radius", "algorithm", "k"), """\
res = maths.trace_view(env, params, n, seed, kernel, radius, algorithm)
K = len(res["residuals"])
k = min(k, K - 1)
print(f"iterations to certify: {K}")
print(f"Bellman residual at k = {k}: {res['residuals'][k]:.2e}")
print(f"actions changed at this step: {int(res['n_changed'][k])}")
print(f"average V_k: {res['values'][k].mean():.3f}")
""", imports="from ibe_core.service import maths"),
    "robust": Recipe("Robust", ("train_radius", "eval_radius", "uncertainty", "delta"), """\
training = service.robust_training(env, params, n, seed, train_radius, uncertainty=uncertainty, delta=delta)
table = service.robust_evaluation(env, params, training, eval_radius, uncertainty)
best, ours = table.iloc[0], table.iloc[1:].dropna(subset=["value"])
top = ours.loc[ours["value"].idxmax()]
checked = ours.dropna(subset=["within_bound"])
print(f"robust optimum on the target: {best['value']:.3f}")
print(f"best trained policy: {top['policy']}: {top['value']:.3f}")
print(f"evaluation error within bound: {int(checked['within_bound'].sum())} of {len(checked)}")
"""),
    "experiments": Recipe("Experiments", ("figure", "methods", "sizes", "runs", "radius"), """\
rows = service.sweep_cells(env, params, figure, methods, sizes, runs, seed, radius)
metric = service.figure_spec(figure).metric
print(f"cells: {len(rows)}")
print(rows.groupby(["method", "n"])[metric].mean().unstack().round(4))  # the curves' means
"""),
}


def _literal(value: object) -> str:
    """Python source for a setting: lists and tuples of plain values, numbers, strings, None."""
    if isinstance(value, (list, tuple)):
        inner = ", ".join(_literal(v) for v in value)
        return f"({inner},)" if isinstance(value, tuple) and len(value) == 1 else (
            f"({inner})" if isinstance(value, tuple) else f"[{inner}]")
    if hasattr(value, "item"):  # a numpy scalar
        value = value.item()
    if isinstance(value, bool) or value is None or isinstance(value, (int, float, str)):
        return repr(value)
    raise ValueError(f"a setting of type {type(value).__name__} cannot be written as code")


def snippet(page: str, env: str, params: Params, n: int, seed: int, controls: Mapping[str, object]) -> str:
    """The script that prints the numbers ``page`` shows for these settings.

    Parameters
    ----------
    page : one of :data:`RECIPES` (``"policy"``, ``"robust"``, ...)
    env, params, n, seed : the shared settings (``params`` a ``params_key``)
    controls : the page's own controls by the names of its recipe

    Raises
    ------
    ValueError
        For an unknown page, a missing control, or uploaded data (a file a script cannot name).
    """
    if page not in RECIPES:
        raise ValueError(f"Unknown page {page!r}; choose one of {', '.join(RECIPES)}")
    recipe = RECIPES[page]
    own, uploaded = split_transitions(tuple(params))
    if env == UPLOADED or uploaded is not None:  # (whatever the controls: no script can name the file)
        raise ValueError("this view uses uploaded data, which a script cannot name: load the same file with "
                         "ibe_core.io and call the service with it")
    missing = [name for name in recipe.controls if name not in controls]
    if missing:
        raise ValueError(f"the {recipe.title} snippet needs the control(s) {', '.join(missing)}")
    shared = {"env": env, "params": None, "n": int(n), "seed": int(seed)}
    lines = [f'"""IBE Lab, {recipe.title} page: prints the numbers the page shows for these settings."""',
             "from ibe_core import service", *([recipe.imports] if recipe.imports else []),
             "",
             f"env = {_literal(shared['env'])}",
             "params = service.params_key({" + ", ".join(f"{name!r}: {_literal(value)}" for name, value in own)
             + "})  # the environment's parameters",
             f"n, seed = {shared['n']}, {shared['seed']}  # target samples and their seed"]
    lines += [f"{name} = {_literal(controls[name])}" for name in recipe.controls]
    return "\n".join(lines) + "\n\n" + recipe.body


def page_numbers(output: str) -> dict[str, str]:
    """The ``label: value`` lines a snippet printed (other lines, such as a table, are skipped)."""
    out = {}
    for line in output.splitlines():
        label, sep, value = line.rpartition(": ")
        if sep and label and not line.startswith(" "):
            out[label] = value
    return out
