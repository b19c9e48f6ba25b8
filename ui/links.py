"""Settings in the URL: read a link once per session, mirror the settings into ``st.query_params`` every run.

The codec itself is :mod:`ui.query` (pure); this module knows the
dashboard's settings and what is valid for them, which may depend on the
environment (a state index, a feature map), and checks a link's
environment parameters with the environment itself, one value at a time,
so a bad value loses only itself.
"""
from __future__ import annotations

from collections.abc import Mapping
from urllib.parse import urlencode

import streamlit as st

from ibe_core import service
from ibe_core.service import policy as plans
from ui import cache, maths, pins, query, scenarios, uploads

READ_FLAG = "_link_read"
WARNINGS = "_link_warnings"
# URL keys of environment parameters whose own name would be unclear or clash.
PARAM_URL = {"desc": "map", "seed": "kseed"}
MAX_SEED = 2**32 - 1
RUNS = (1, 20)
RADIUS = (0.0, 0.5)
CRB_SIZES = (1, 10, 100, 1000, 10000)
EST_SIZES = (1, 5, 10, 50, 100, 500, 1000, 5000, 10000)
EXP_SIZES = (1, 5, 10, 50, 100, 150, 500, 1000, 5000, 10000)
MAX_PARAM_INT = 2**31 - 1
#: Steps of the Policy page's episode (frames of its animation).
ROLL_STEPS = (5, 100)
#: The largest iteration k a Planning link may name (the page shows at most the last one it computed).
MAX_PLAN_ITER = 1_000_000
#: Settings keys of the Side-information page's three corner pickers (their defaults depend on the pair).
CORNERS = tuple(f"si_corner_{i}" for i in range(3))
# The link's flag for uploaded data (kept on the server, in the session that uploaded them).
DATA_URL = "data"
DATA_KINDS = ("problem", "transitions")


def env_field() -> query.Field:
    return query.choice("env", "env", cache.env_names())


def param_fields(env: str) -> list[query.Field]:
    """One field per parameter of ``env``, typed after its default."""
    fields = []
    for name, default in cache.default_params(env):
        url, key = PARAM_URL.get(name, name), f"param_{name}"
        if name == "desc":
            fields.append(query.grid_map(url, key))
        elif isinstance(default, bool):
            fields.append(query.flag(url, key))
        elif isinstance(default, int):
            fields.append(query.integer(url, key, 0, MAX_PARAM_INT))
        else:
            fields.append(query.number(url, key))
    return fields


def page_fields(view: Mapping, maps: list[str], figure: int | None) -> list[query.Field]:
    """The shared budget and seed and every page's own controls, for one environment ``view``."""
    estimators = list(service.ESTIMATORS)
    fields = [
        scenario_field(),
        query.integer("seed", "seed", 0, MAX_SEED),
        query.integer("n", "n", 1, service.MAX_BUDGET),
        query.integer("s", "pair_state", 0, view["n_states"] - 1),
        query.integer("a", "pair_action", 0, view["n_actions"] - 1),
        query.choice("si", "si_kind", list(service.KIND_LABELS)),
        query.choice("phi", "si_feature_map", maps),
        query.choice("mode", "si_mode", list(service.SIDE_INFO_MODES)),
        query.number("slack", "si_slack", 0.0, 2.0),
        query.number("factor", "si_factor", 0.05, 1.5),
        query.choices("est", "est_methods", estimators),
        query.choices("sizes", "est_sizes", EST_SIZES),
        query.integer("runs", "est_runs", *RUNS),
        query.choice("crb", "crb_n", CRB_SIZES),
        query.number("prior", "fim_mean_bound", 0.05, 0.5),
        query.choice("policy", "policy_method", estimators),
        query.integer("slice", "policy_slice", 0, max(len(view["slices"]), 1) - 1),
        query.choice("compare", "policy_compare", ["auto", "side", "one", "stacked"]),
        query.integer("panel", "policy_panel", 0, 2),
        query.flag("vals", "policy_values"),
        query.integer("eplan", "roll_plan", 0, 2),
        query.choice("efrom", "roll_from", ["start", "selected"]),
        query.integer("esteps", "roll_steps", *ROLL_STEPS),
        query.integer("eseed", "roll_seed", 0, MAX_SEED),
        query.choice("pest", "pair_method", estimators),
        query.choice("pn", "pair_n", list(service.PAIR_SIZES)),
        query.flag("present", "present"),
        query.number("rtrain", "robust_train_radius", *RADIUS),
        query.number("reval", "robust_eval_radius", *RADIUS),
        query.choice("set", "robust_uncertainty", ["tv", "kl", "chi2"]),
        query.choice("rmode", "robust_radius_mode", ["slider", "data"]),
        query.choice("delta", "robust_delta", list(pins.DELTAS)),
        query.choice("rmethod", "robust_method", estimators),
        query.choice("advk", "adv_kernel", list(maths.KERNEL_LABELS)),
        query.integer("advs", "adv_state", 0, view["n_states"] - 1),
        query.integer("adva", "adv_action", 0, view["n_actions"] - 1),
        query.flag("price", "price_show"),
        query.choices("pmethods", "price_methods", estimators),
        query.choices("psets", "price_sets", list(plans.UNCERTAINTY_LABELS)),
        query.choice("pvalue", "price_column", ["robust", "nominal"]),
        query.choice("world", "si_world", list(maths.WORLD_LABELS)),
        *(query.integer(f"c{i + 1}", key, 0, view["n_states"] - 1) for i, key in enumerate(CORNERS)),
        query.choice("pk", "plan_kernel", list(maths.KERNEL_LABELS)),
        query.choice("alg", "plan_method", ["vi", "pi"]),
        query.number("rplan", "plan_radius", *RADIUS),
        query.integer("k", "plan_iter", 0, MAX_PLAN_ITER),
        query.flag("teacher", "teacher"),
        *pins.fields(),
        query.choice("fig", "exp_figure", list(service.sweep_figures())),
        query.choices("xsizes", "exp_sizes", EXP_SIZES),
        query.integer("xruns", "exp_runs", *RUNS),
        query.number("radius", "exp_radius", *RADIUS),
    ]
    if figure is not None:
        fields.append(query.choices("methods", "exp_methods", service.figure_methods(figure)[0]))
    return fields


def _checked_params(env: str, values: dict, warnings: list[str]) -> dict:
    """The link's parameter values the environment accepts, each tried alone on top of the defaults."""
    defaults = dict(cache.default_params(env))
    fields = {f.key: f for f in param_fields(env)}

    def as_params(widget_values: dict) -> service.Params:
        merged = dict(defaults)
        for key, value in widget_values.items():
            name = key.removeprefix("param_")
            merged[name] = service.parse_map(value) if name == "desc" else value
        return service.params_key(merged)

    kept = {}
    for key, value in values.items():
        try:
            cache.environment_view(env, as_params({key: value}))
        except ValueError as exc:
            warnings.append(f"{fields[key].url}: {exc}; {fields[key].url} keeps its default")
        else:
            kept[key] = value
    try:
        cache.environment_view(env, as_params(kept))
    except ValueError as exc:
        warnings.append(f"the link's environment parameters do not fit together ({exc}); using the defaults")
        kept = {}
    return kept


def scenario_field() -> query.Field:
    return query.choice("scenario", "scenario", list(scenarios.SCENARIOS))


def read(state, scenario_settings) -> None:
    """Fill ``state`` from the URL's query once per session; keep the warnings for ``show_warnings``.

    A link is written relative to its scenario (:func:`current`), so the
    link's scenario is applied first (``scenario_settings(name)``: every
    setting of that scenario) and its other entries on top.
    """
    if state.get(READ_FLAG):
        return
    state[READ_FLAG] = True
    given = {key: st.query_params[key] for key in st.query_params}
    if not given:
        return
    named, _ = query.decode(given, [scenario_field()], known=given.keys())  # (a bad name is reported below)
    if named.get("scenario", scenarios.DEFAULT_SCENARIO) != scenarios.DEFAULT_SCENARIO:
        state.update(scenario_settings(named["scenario"]))
    warnings: list[str] = []
    env_values, w = query.decode(given, [env_field()], known=given.keys() - {"env"})
    warnings += w
    env = env_values.get("env", state.get("env", "frozen_lake"))
    params_raw, w = query.decode(given, param_fields(env), known=given.keys() - {f.url for f in param_fields(env)})
    warnings += w
    params = _checked_params(env, params_raw, warnings)

    merged = dict(cache.default_params(env))
    merged.update({k.removeprefix("param_"): (service.parse_map(v) if k == "param_desc" else v)
                   for k, v in params.items()})
    key = service.params_key(merged)
    view = cache.environment_view(env, key)
    maps = cache.feature_maps(env, key)
    figure_values, _ = query.decode(given, [query.choice("fig", "exp_figure", list(service.sweep_figures()))],
                                    known=given.keys())
    figure = figure_values.get("exp_figure", state.get("exp_figure"))
    own = {"env", *(f.url for f in param_fields(env))}
    values, w = query.decode({k: v for k, v in given.items() if k not in own | {DATA_URL}},
                             page_fields(view, maps, figure))
    warnings += w
    warnings += _data_warnings(given)
    if env_values:
        state["env"] = env
    state.update(params)
    state.update(values)
    if any(k in values for k in CORNERS):
        _keep_corners(state, env)
    state[WARNINGS] = warnings


def _owner_params(state, env: str) -> service.Params:
    """The environment parameters ``state`` holds, the defaults for those it does not hold yet."""
    values = dict(cache.default_params(env))
    for name in values:
        if f"param_{name}" in state:
            value = state[f"param_{name}"]
            values[name] = service.parse_map(value) if name == "desc" else value
    return service.params_key(values)


def _corner_defaults(env: str, params: service.Params, s: int, a: int) -> dict[str, int]:
    try:
        corners = maths.default_states(env, params, s, a, "pair")
    except ValueError:
        return {}
    return dict(zip(CORNERS, corners))


def _keep_corners(state, env: str) -> None:
    """A link's corners stay: the Side-information page keeps corners made for the pair shown."""
    params = _owner_params(state, env)
    s, a = int(state.get("pair_state", 0)), int(state.get("pair_action", 0))
    for key, value in _corner_defaults(env, params, s, a).items():
        state.setdefault(key, value)
    state["si_corners_for"] = (env, params, s, a)


def data_field() -> query.Field:
    return query.choices(DATA_URL, DATA_URL, list(DATA_KINDS))


def _data_warnings(given: Mapping[str, str]) -> list[str]:
    """A link made with uploaded data opens without them: say what is shown instead."""
    values, warnings = query.decode({k: v for k, v in given.items() if k == DATA_URL}, [data_field()])
    kinds = values.get(DATA_URL, [])
    if kinds:
        what = " and ".join({"problem": "an uploaded problem", "transitions": "uploaded target transitions"}[k]
                            for k in kinds)
        warnings.append(f"this view was made with {what}, which stay in the browser session that uploaded them; "
                        "it shows the built-in environment and simulated samples instead — upload the same "
                        "file(s) (Environment page, sidebar) to see that view")
    return warnings


def unknown_page() -> str | None:
    """The page name a link asked for when no page has it (Streamlit then runs the entry page)."""
    from streamlit.runtime.scriptrunner import get_script_run_ctx

    ctx = get_script_run_ctx()
    manager = getattr(ctx, "pages_manager", None)
    name = getattr(manager, "intended_page_name", None) if manager is not None else None
    if not name:
        return None
    known = {page.get("url_pathname") for page in manager.get_pages().values()}
    return None if name in known else str(name)


def show_warnings(state) -> None:
    """The link's refused values, once, at the top of the page that opened it."""
    page = unknown_page()
    if page is not None:
        st.warning(f"Link: there is no page {query.markdown(query.safe(page))}; this is the lesson page.", icon="🔗")
    for text in state.pop(WARNINGS, []):  # (the link's own words: literal, never markdown)
        st.warning(f"Link: {query.markdown(text)}.", icon="🔗")


def state_params(state, env: str) -> service.Params:
    """The environment parameters the sidebar holds now (``ValueError`` if the typed map is malformed).

    For the uploaded problem, the parameters that name it (``service.uploads.problem_params``).
    """
    if env == uploads.UPLOADED:
        return uploads.problem_params(state)
    values = {}
    for name, _ in cache.default_params(env):
        value = state[f"param_{name}"]
        values[name] = service.parse_map(value) if name == "desc" else value
    return service.params_key(values)


def current(state, defaults: Mapping[str, object]) -> dict[str, str]:
    """The query for the settings now in ``state`` (only what differs from ``defaults``).

    ``defaults`` are what a link is written relative to: the chosen
    scenario's settings (with the default scenario's name, so that the link
    names the scenario) make ``?scenario=<name>`` alone the scenario's view.
    """
    env = state["env"]
    try:
        params = state_params(state, env)
        view = cache.environment_view(env, params)
        maps = cache.feature_maps(env, params)
    except ValueError:
        # A map being typed may be invalid for a moment: mirror the rest with the default map's limits.
        env = env if env != uploads.UPLOADED else "frozen_lake"
        view = cache.environment_view(env, cache.default_params(env))
        maps = cache.feature_maps(env, cache.default_params(env))
    # An uploaded problem has no name a link could carry: the data flag says it is in use.
    fields = [*([env_field()] if env != uploads.UPLOADED else []), *param_fields(env),
              *page_fields(view, maps, state.get("exp_figure")), data_field()]
    values = {f.key: state[f.key] for f in fields if f.key in state}
    values[DATA_URL] = uploads.in_use(state, env, view["n_states"], view["n_actions"])
    corners = {}
    if any(k in values for k in CORNERS):
        # The corners' defaults are the pair's likeliest next states (what the page starts from); corners
        # made for another pair are stale (the page puts them back to the defaults in this run).
        owner = (env, _owner_params(state, env), int(state.get("pair_state", 0)), int(state.get("pair_action", 0)))
        if env == uploads.UPLOADED or state.get("si_corners_for") != owner:
            values = {k: v for k, v in values.items() if k not in CORNERS}
        else:
            corners = _corner_defaults(*owner)
    return query.encode(values, {**defaults, **corners, DATA_URL: []}, fields)


def write(state, defaults: Mapping[str, object]) -> dict[str, str]:
    """Mirror the settings into the URL (only when they changed); returns the query."""
    wanted = current(state, defaults)
    if {key: st.query_params[key] for key in st.query_params} != wanted:
        st.query_params.from_dict(wanted)
    return wanted


def link_box(wanted: Mapping[str, str]) -> None:
    """The "copy link to this view" control: the full URL in a code box (its copy button copies it)."""
    base = st.context.url or ""
    link = f"{base}?{urlencode(wanted)}" if wanted else base or "(the page's address: every setting is at its default)"
    with st.expander("🔗 Copy link to this view"):
        st.caption("This address opens this page with these settings; the button at its right copies it.")
        st.code(link, language=None, wrap_lines=True)
        if DATA_URL in wanted:
            st.caption("⚠️ Uploaded data are in use: they stay in this browser session, so whoever opens this "
                       "link sees a built-in environment and simulated samples instead (with a warning).")
