"""A pinned A setting (the A/B comparison of the Policy and Robust pages) as one compact URL value.

``?pa=env:taxi,n:300,seed:0,m:vanilla,alpha:0.4`` pins A on the Policy page,
``?ra=...,rtrain:0.2,reval:0.1,set:kl`` on the Robust page.  Inside the
value every item is ``key:value`` with the same keys and the same checks as
the link's own settings (:mod:`ui.query` fields), the environment's
parameters included (only those that differ from the environment's
defaults).  A value that fails any check is refused whole, with one warning
naming what is wrong: half a setting would compare against the wrong A.
"""
from __future__ import annotations

from ibe_core import service
from ibe_core.service import policy as plans
from ui import cache, query

#: Failure probabilities offered for the data-driven R′ (the Robust page's choice and its link value).
DELTAS = (0.01, 0.05, 0.1, 0.2)


def _extras(kind: str) -> list[tuple[str, query.Field]]:
    """The page's own items of a pin: (key in the pinned setting, field)."""
    from ui import links

    out = [("method", query.choice("m", "method", list(service.ESTIMATORS)))]
    if kind == "robust":
        out += [("R_train", query.number("rtrain", "R_train", *links.RADIUS)),
                ("R_eval", query.number("reval", "R_eval", *links.RADIUS)),
                ("set", query.choice("set", "set", list(plans.UNCERTAINTY_LABELS))),
                ("delta", query.choice("delta", "delta", list(DELTAS)))]
    return out


_OPTIONAL = {"delta"}  # absent: the slider's R′ was pinned, not data-driven radii


def _shared_fields() -> list[query.Field]:
    from ui import links

    return [links.env_field(), query.integer("n", "n", 1, service.MAX_BUDGET),
            query.integer("seed", "seed", 0, links.MAX_SEED)]


def _param_fields(env: str) -> list[query.Field]:
    from ui import links

    return links.param_fields(env)


def encode(pin: dict, kind: str) -> str:
    """The URL value of a pinned setting (``kind``: ``"policy"`` or ``"robust"``)."""
    items = [(f.url, f.format(pin[f.key])) for f in _shared_fields()]
    defaults = dict(cache.default_params(pin["env"]))
    values = dict(pin["params"])
    for field in _param_fields(pin["env"]):
        name = field.key.removeprefix("param_")
        value = values.get(name, defaults.get(name))
        if value == defaults.get(name):
            continue
        items.append((field.url, field.format("\n".join(value) if name == "desc" else value)))
    for key, field in _extras(kind):
        if pin.get(key) is not None:
            items.append((field.url, field.format(pin[key])))
    return ",".join(f"{k}:{v}" for k, v in items)


def _split(text: str) -> dict[str, str]:
    items: dict[str, str] = {}
    for part in text.split(","):
        key, sep, value = part.partition(":")
        if not sep or not key:
            raise ValueError(f"{query.safe(part)!s} is not key:value")
        if key in items:
            raise ValueError(f"{query.safe(key)!s} is repeated")
        items[key] = value
    return items


def _take(items: dict[str, str], field: query.Field, required: bool = True):
    if field.url not in items:
        if required:
            raise ValueError(f"{field.url} is missing")
        return None
    try:
        return field.parse(items.pop(field.url))
    except ValueError as exc:
        raise ValueError(f"{field.url}: {exc} (allowed: {field.allowed})") from None


def decode(text: str, kind: str) -> dict:
    """The pinned setting of a URL value; ``ValueError`` naming the first item that cannot be used."""
    items = _split(text)
    env_f, n_f, seed_f = _shared_fields()
    env = _take(items, env_f)
    pin = {"env": env, "n": _take(items, n_f), "seed": _take(items, seed_f)}
    merged = dict(cache.default_params(env))
    for field in _param_fields(env):
        value = _take(items, field, required=False)
        if value is not None:
            name = field.key.removeprefix("param_")
            merged[name] = service.parse_map(value) if name == "desc" else value
    pin["params"] = service.params_key(merged)
    try:
        cache.environment_view(env, pin["params"])  # the environment's own checks
    except ValueError as exc:
        raise ValueError(f"{env} refuses the pinned parameters ({exc})") from None
    for key, field in _extras(kind):
        pin[key] = _take(items, field, required=key not in _OPTIONAL)
    if items:
        raise ValueError(f"{query.safe(next(iter(items)))!s} is not an item of a pinned setting")
    return pin


def field(url: str, key: str, kind: str) -> query.Field:
    """The link's field of one page's pin (settings ``key``, e.g. ``ab_policy``)."""
    return query.Field(url, key, lambda text: decode(text, kind), lambda pin: encode(pin, kind),
                       "a pinned setting written env:…,n:…,seed:…,m:… (and the page's own items)")


FIELDS = (("pa", "ab_policy", "policy"), ("ra", "ab_robust", "robust"))


def fields() -> list[query.Field]:
    """Both pages' pin fields."""
    return [field(url, key, kind) for url, key, kind in FIELDS]
