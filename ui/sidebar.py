"""Shared settings: their defaults (one place), the sidebar that edits them, and a reader.

Streamlit runs ``pages/`` in its folder mode, where a fresh server's first
request runs the requested page file on its own; so every page (``app.py``
included) starts with ``show(title)``, which sets the page up and draws the
navigation and the shared sidebar.

Every setting lives in ``st.session_state`` under the key of the widget that
edits it.  ``init_state`` fills in the defaults once and, on every run,
re-assigns the values it already holds, which keeps a page's choices when
the visitor goes to another page and back (Streamlit otherwise forgets the
state of widgets that were not drawn in a run).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import streamlit as st

from ibe_core import service
from ui import cache, links, maths, scenarios, uploads

# The pages in lesson order: (script relative to app.py, label, icon).  The
# default navigation is hidden (``client.showSidebarNavigation``) because
# folder mode would name the entry page after its file and sort the others
# alphabetically; ``show`` draws these links instead.
PAGES = (
    ("app.py", "Lesson", "🧪"),
    ("pages/environment.py", "Environment", "🗺️"),
    ("pages/side_information.py", "Side information", "🧭"),
    ("pages/estimation.py", "Estimation", "📈"),
    ("pages/policy.py", "Policy", "🎯"),
    ("pages/planning.py", "Planning", "🧮"),
    ("pages/robust.py", "Robust", "🛡️"),
    ("pages/experiments.py", "Experiments", "🧪"),
)

# Defaults of every setting, shared (sidebar) and per page.  Environment
# parameters (``param_<name>``) come from ``envs.parameters`` of the chosen
# environment instead, see ``_env_param_defaults``.
DEFAULTS: dict[str, object] = {
    "scenario": scenarios.DEFAULT_SCENARIO,
    "env": "frozen_lake",
    "seed": 0,
    "n": 500,
    # Environment and Side-information pages: the pair (s, a) looked at.
    "pair_state": 0,
    "pair_action": 0,
    # Side-information page.
    "si_kind": "distance",
    "si_feature_map": service.ALL_FEATURES,
    "si_mode": "oracle",
    "si_slack": 0.2,
    "si_factor": 0.5,
    # Estimation page (small by default so the page answers in seconds).
    "est_methods": ["vanilla", "vanilla_source", "distance", "moment", "density_global", "density_local"],
    "est_sizes": [10, 100, 1000],
    "est_runs": 3,
    "crb_n": 100,
    "fim_mean_bound": service.FIM_MEAN_BOUND,
    # ... and its scrubber over one pair's sample size (ui.watch).
    "pair_method": "density_local",
    "pair_n": 10,
    # Policy page.
    "policy_method": "density_local",
    "policy_slice": 0,
    "policy_compare": "auto",
    "policy_panel": 0,
    "policy_values": False,
    # Its episode ("Watch one episode", ui.watch): which plan, from where, how long, its seed.
    "roll_plan": 0,
    "roll_from": "start",
    "roll_steps": 30,
    "roll_seed": 0,
    "present": False,
    # Robust page: the paper's experiments use R = R' = 0.1.
    "robust_train_radius": 0.1,
    "robust_eval_radius": 0.1,
    "robust_uncertainty": "tv",
    "robust_radius_mode": "slider",
    "robust_delta": 0.05,
    # Experiments page.
    "exp_figure": 2,
    "exp_methods": None,  # filled in below: the figure's readable defaults
    "exp_runs": 3,
    "exp_sizes": [10, 100, 1000],
    "exp_radius": 0.1,
    # The lesson's instructor view (notes and expected answers), opened by ``?teacher=1``.
    "teacher": False,
    # The pages' own sections (ui.maths) and the Planning page: kept alive and in the link like the rest.
    **maths.DEFAULTS,
    **maths.PLANNING_DEFAULTS,
}

# Always: a wide formula scrolls sideways on a phone instead of being cut.  A page may draw a figure
# twice, for a wide screen (container key ``wide_only_*``) and for a phone (``phone_only_*``): the browser
# shows the one that fits, at the width where Streamlit stacks its columns.
PHONE_WIDTH = 360  # px a phone's figure is drawn for (a 390-px screen less the page's margins)
BASE_CSS = """<style>
.katex-display { overflow-x: auto; overflow-y: hidden; padding-bottom: 4px; }
@media (max-width: 700px) { [class*="st-key-wide_grid"] .textpoint { display: none; } }
@media (max-width: 640px) { [class*="st-key-wide_only"] { display: none; } }
@media (min-width: 641px) { [class*="st-key-phone_only"] { display: none; } }
</style>"""

# Presentation mode: metrics and body text readable from the back of a room.
# The metric rules name the value's own paragraph and outrank the body-text rule (which would shrink it).
PRESENT_CSS = """<style>
.stMainBlockContainer p, .stMainBlockContainer li { font-size: 1.25rem; }
.stMainBlockContainer [data-testid="stMetricValue"],
.stMainBlockContainer [data-testid="stMetricValue"] p { font-size: 3rem; }
.stMainBlockContainer [data-testid="stMetricLabel"] p { font-size: 1.3rem; }
</style>"""

# Curves of a sweep figure: a readable default, fewer in presentation mode.
READABLE_CURVES = 6
PRESENT_CURVES = 4
PREFERRED_CURVES = ("vanilla", "distance", "moment", "density_local", "q_learning", "dro", "dro_conservative")

# How the Policy page lays out its three policies.
COMPARE = {"auto": "auto", "side": "side by side", "one": "one at a time", "stacked": "stacked"}

# The shift parameters shown first; any other keyword of envs.make goes under "More".
MAIN_PARAMS = ("r_s", "r_t", "alpha", "gamma")
PARAM_LABELS = {
    "r_s": "r_s — source concentration",
    "r_t": "r_t — target concentration",
    "alpha": "α — intended/opposite split",
    "gamma": "γ — discount",
    "seed": "kernel seed (random states of Table 4)",
    "desc": "map (one row per line)",
}


# Bounds of every numeric control (environment parameters by name, then the
# shared seed and budget).  They keep every page's numbers finite: a goal
# reward of 1e308 overflows the values, a discount of 1 never converges.  A
# value outside them is refused with a message and put back to its default
# before its widget is drawn.  (The widgets get no ``min_value``/``max_value``:
# Streamlit would silently replace an out-of-range value by the minimum.)
PARAM_BOUNDS: dict[str, tuple[float, float]] = {
    "r_s": (0.0, 1.0),
    "r_t": (0.0, 1.0),
    "alpha": (0.0, 1.0),
    "gamma": (0.0, 0.99),
    "goal_reward": (-1000.0, 1000.0),
    "seed": (0, links.MAX_PARAM_INT),
}
#: Any other numeric parameter: at most this in absolute value.
OTHER_PARAM_LIMIT = 1000.0
SEED_BOUNDS = (0, links.MAX_SEED)
BUDGET_BOUNDS = (1, service.MAX_BUDGET)


def _bounds(name: str, default: object) -> tuple[float, float]:
    low, high = PARAM_BOUNDS.get(name, (-OTHER_PARAM_LIMIT, OTHER_PARAM_LIMIT))
    return (int(low), int(high)) if isinstance(default, int) else (float(low), float(high))


def _within(value: object, low, high, integer: bool) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    if integer and not float(value).is_integer():
        return False
    return low <= value <= high  # False for NaN


def refuse_out_of_range(key: str, name: str, low, high, default, message: str | None = None) -> None:
    """Before its widget is drawn: a stored value outside ``[low, high]`` is refused and reset.

    ``message`` (formatted with ``value``) replaces the default wording.
    """
    value = st.session_state.get(key, default)
    integer = isinstance(default, int)
    if not _within(value, low, high, integer):
        if message:
            text = message.format(value=value)
        else:
            kind, lo, hi = ("an integer", str(low), str(high)) if integer else ("a number", f"{low:g}", f"{high:g}")
            text = f"{name} must be {kind} in [{lo}, {hi}], got {value!r}"
        st.error(f"{text}; it is back at {default}.")
        st.session_state[key] = default


@dataclass(frozen=True)
class Settings:
    """What every page needs from the sidebar, in hashable form."""

    env: str
    params: service.Params
    seed: int
    n: int


def pretty(env: str, upload: str | None = None) -> str:
    """``frozen_lake`` -> ``Frozen Lake``; the uploaded problem by its file name ``upload``."""
    if env == uploads.UPLOADED:
        return f"📂 {upload or service.env_title(env)}"
    return service.env_title(env)


def _env_param_defaults(env: str) -> dict[str, object]:
    """Widget values for the environment's default parameters (maps as text)."""
    return {
        f"param_{name}": service.format_map(value) if name == "desc" else value
        for name, value in cache.default_params(env)
    }


def reset_env_params() -> None:
    """Put the chosen environment's parameters back to the paper's values."""
    for key, value in _env_param_defaults(st.session_state["env"]).items():
        st.session_state[key] = value
    st.session_state["pair_state"] = 0
    st.session_state["pair_action"] = 0
    st.session_state["policy_slice"] = 0


def change_env() -> None:
    """A new environment: its paper parameters, and a figure the paper draws for it if the current one is not."""
    reset_env_params()
    env = st.session_state["env"]
    own = service.nearest_figures(env)
    if own and st.session_state.get("exp_figure") not in own:
        st.session_state["exp_figure"] = own[0]
        reset_sweep_methods()


def apply_scenario() -> None:
    """Put every setting to the chosen scenario's values (one click sets parameters and page controls)."""
    st.session_state.update(_scenario_settings(st.session_state["scenario"]))


def _scenario_settings(name: str) -> dict[str, object]:
    return scenarios.settings(name, DEFAULTS, _env_param_defaults)


def _link_base(state) -> dict[str, object]:
    """What the link is written relative to: the chosen scenario's settings (the defaults, for the paper's)."""
    base = _scenario_settings(state["scenario"])
    if state["env"] != base["env"]:  # the scenario's world left: that world's own defaults
        base.update(_env_param_defaults(state["env"]))
    base["scenario"] = DEFAULTS["scenario"]  # (so that the link names the scenario)
    return base


def _scenario_picker() -> None:
    st.selectbox("Scenario", list(scenarios.SCENARIOS), key="scenario", on_change=apply_scenario,
                 format_func=lambda name: scenarios.SCENARIOS[name].label,
                 help="Sets the environment, its parameters and the pages' controls in one click.")
    name = st.session_state["scenario"]
    chosen = _scenario_settings(name)
    changed = any(st.session_state.get(key) != value for key, value in chosen.items()
                  if key in scenarios.SCENARIOS[name].values or key == "env")
    st.caption(scenarios.SCENARIOS[name].explanation + (" *(Settings changed since.)*" if changed else ""))


def init_state() -> None:
    """Defaults for missing settings; keep the others alive across pages."""
    state = st.session_state
    for key, value in DEFAULTS.items():
        state[key] = state[key] if key in state else (list(value) if isinstance(value, list) else value)
    for key, value in _env_param_defaults(state["env"]).items():
        state[key] = state[key] if key in state else value


def _param_widget(name: str, default: object) -> None:
    key = f"param_{name}"
    label = PARAM_LABELS.get(name, name.replace("_", " "))
    if name == "desc":
        st.text_area(label, key=key, height=130,
                     help="S start, F frozen, H hole, P prize, G goal (Frozen Lake); "
                          "the page shows the core's message if a map is not valid.")
    elif isinstance(default, bool):
        st.checkbox(label, key=key)
    else:
        low, high = _bounds(name, default)
        refuse_out_of_range(key, name, low, high, default)
        allowed = f"Allowed: {low:g} to {high:g}."
        if isinstance(default, int):
            st.number_input(label, key=key, step=1, help=allowed)
        else:
            fmt, step = float_format(default)
            st.number_input(label, key=key, step=step, format=fmt, help=allowed)


def float_format(default: float) -> tuple[str, float]:
    """The number input's format and step for a parameter whose default is ``default``.

    Three significant digits of the default's magnitude (at least three decimals), and a
    step of one unit in its leading digit (0.05 from 0.1 up): MountainCar's force 0.0007
    reads ``0.000700`` and steps by 0.0001, where ``%.3f`` would show ``0.001``.
    """
    size = abs(float(default))
    if size >= 0.1 or size == 0 or not math.isfinite(size):
        return "%.3f", 0.05
    lead = math.floor(math.log10(size))
    return f"%.{min(2 - lead, 12)}f", 10.0**lead


def show(title: str) -> None:
    """Set up a page: config, settings kept across pages, navigation, shared sidebar."""
    st.set_page_config(page_title=f"{title} · IBE Lab", page_icon="🧪", layout="wide")
    state = st.session_state
    state[uploads.PAGE] = title
    links.read(state, _scenario_settings)
    init_state()
    uploads.sync(state)
    _navigation()
    render()
    st.markdown(BASE_CSS + (PRESENT_CSS if state["present"] else ""), unsafe_allow_html=True)
    links.show_warnings(state)
    wanted = links.write(state, _link_base(state))
    with st.sidebar:
        links.link_box(wanted)


def _navigation() -> None:
    with st.sidebar:
        for path, label, icon in PAGES:
            st.page_link(path, label=label, icon=icon)
        st.divider()


def render() -> None:
    """The shared sidebar: environment, its parameters, seed and sample budget."""
    with st.sidebar:
        _scenario_picker()
        state = st.session_state
        upload = uploads.problem_name(state)
        names = cache.env_names() + ([uploads.UPLOADED] if upload else [])
        st.selectbox("Environment", names, key="env", format_func=lambda env: pretty(env, upload),
                     on_change=change_env)
        defaults = dict(cache.default_params(state["env"]))
        main = [name for name in MAIN_PARAMS if name in defaults]
        for name in main:
            _param_widget(name, defaults[name])
        if "desc" in defaults:
            _param_widget("desc", defaults["desc"])
        rest = [name for name in defaults if name not in main and name != "desc"]
        if rest:
            with st.expander("More environment parameters"):
                for name in rest:
                    _param_widget(name, defaults[name])
        if defaults:
            st.button("Reset to the paper's values", key="reset_params", on_click=reset_env_params)
        else:
            st.caption("An uploaded problem: its kernels, rewards and discount are the file's.")
        st.divider()
        refuse_out_of_range("seed", "sampling seed", *SEED_BOUNDS, DEFAULTS["seed"])
        st.number_input("Sampling seed", key="seed", step=1,
                        help="Seeds the target samples; the same seed gives the same samples on every page. "
                             f"Allowed: {SEED_BOUNDS[0]} to {SEED_BOUNDS[1]}.")
        refuse_out_of_range("n", "sample budget n", *BUDGET_BOUNDS, DEFAULTS["n"],
                            message=f"sample budget n must be a whole number in [{BUDGET_BOUNDS[0]}, "
                                    f"{BUDGET_BOUNDS[1]:,}], got {{value!r}}")
        env, sizes, why = _sizes(state)
        sample = None if sizes is None else uploads.transitions_for(state, env, *sizes)
        replaced = sample is not None and not uploads.sweep_page(state)
        st.number_input("Sample budget n (target transitions)", key="n", step=100, disabled=replaced,
                        help="n pairs (s, a) drawn uniformly, one next state each from the target. "
                             f"Allowed: {BUDGET_BOUNDS[0]} to {BUDGET_BOUNDS[1]}.")
        uploads.transitions_uploader(env, sizes, why, use_here=not uploads.sweep_page(state))
        st.divider()
        st.toggle("Presentation mode", key="present",
                  help="For a projector: larger text in figures and metrics, thicker lines, fewer curves.")


def _sizes(state) -> tuple[str, tuple[int, int] | None, str]:
    """The chosen environment, its (states, actions) if its settings are valid, and why not if they are not."""
    env = state["env"]
    try:
        view = cache.environment_view(env, links.state_params(state, env))
    except ValueError as exc:
        return env, None, f"the environment's settings are not valid ({exc}); fix them first"
    return env, (view["n_states"], view["n_actions"]), ""


def settings() -> Settings:
    """Read the shared settings; a malformed map raises ``ValueError`` (shown by the page).

    Uploaded transitions of the chosen environment are the target sample (``n`` is their
    number), except on the sweep pages (``uploads.SWEEP_PAGES``).
    """
    state = st.session_state
    env = state["env"]
    params = links.state_params(state, env)
    n = state["n"]
    if not uploads.sweep_page(state):
        view = cache.environment_view(env, params)
        sample = uploads.transitions_for(state, env, view["n_states"], view["n_actions"])
        if sample is not None:
            params, n = service.with_transitions(params, sample["key"]), sample["count"]
    return Settings(env=env, params=params, seed=int(state["seed"]), n=n)


def page_context() -> tuple[Settings, dict]:
    """What a page starts from: the shared settings and the environment's view (``cache.environment_view``).

    A malformed map or another invalid setting is shown as ``st.error`` and stops the page run
    (``cache.user_errors``), so the page below never sees it.  On a sweep page, uploaded
    transitions of this environment are not used, and the page says so (``uploads.sweep_note``).
    """
    with cache.user_errors():
        cfg = settings()
        view = cache.environment_view(cfg.env, cfg.params)
    if uploads.sweep_page(st.session_state):
        uploads.sweep_note(st.session_state, cfg.env, view["n_states"], view["n_actions"])
    return cfg, view


def offered_methods(cfg: Settings, options: list[str]) -> list[str]:
    """The sweep methods of ``options`` this problem can run, with one line per reason for those left out
    and per caveat on the others (``service.sweep_limits``)."""
    with cache.user_errors():
        limits = cache.sweep_limits(cfg.env, cfg.params)
    for kind, lead in (("unavailable", "Not offered for this problem — "), ("caveats", "")):
        by_reason: dict[str, list[str]] = {}
        for method in options:
            if method in limits[kind]:
                by_reason.setdefault(limits[kind][method], []).append(service.method_label(method))
        for reason, labels in by_reason.items():
            st.caption(f"{lead}{', '.join(labels)}: {reason}.")
    return [m for m in options if m not in limits["unavailable"]]


def readable_methods(figure: int) -> list[str]:
    """A figure's default curves, at most ``READABLE_CURVES`` of them (the paper's order, preferred ones first)."""
    defaults = service.figure_methods(figure)[1]
    preferred = [m for m in defaults if m in PREFERRED_CURVES]
    return (preferred + [m for m in defaults if m not in preferred])[:READABLE_CURVES]


def reset_sweep_methods() -> None:
    """A newly chosen figure starts from its own readable default methods."""
    st.session_state["exp_methods"] = readable_methods(st.session_state["exp_figure"])


DEFAULTS["exp_methods"] = readable_methods(DEFAULTS["exp_figure"])


def remember_stop(request: tuple) -> None:
    """The Stop button: show the finished cells of this request instead of computing the rest."""
    st.session_state["exp_stopped"] = request


def forget_stop() -> None:
    st.session_state.pop("exp_stopped", None)


def keep_valid(key: str, options: list) -> None:
    """Set aside stored multiselect choices that are not among the options; they return when offered again.

    (An uploaded problem may not offer density IBE: the visitor's choice of it comes back with a
    built-in world.  A choice the visitor removes while it is offered is gone.)
    """
    aside_key = f"_{key}_set_aside"
    chosen = list(st.session_state.get(key, []))
    aside = [v for v in st.session_state.get(aside_key, []) if v not in chosen]
    st.session_state[key] = [v for v in chosen if v in options] + [v for v in aside if v in options]
    st.session_state[aside_key] = [v for v in chosen + aside if v not in options]


def clamp(key: str, options: list) -> None:
    """Keep a stored choice valid when the options change (e.g. a smaller map)."""
    if st.session_state.get(key) not in options:
        st.session_state[key] = options[0]
