"""The query-string codec: settings <-> a compact, readable URL query (pure; no Streamlit, no numerics).

A link carries only the settings that differ from their defaults, one URL
key per setting (``?env=taxi&alpha=0.5&reval=0.2``).  Reading a link never
raises: every value that cannot be used (unknown key, malformed, out of
range) is left out and reported in one line that names the parameter, so
the caller can show it and keep that setting's default.  The link is
untrusted text: :func:`markdown` makes any of it literal on a page.

The fields are data (``Field``): a URL key, the settings key it fills, and
a parser/formatter pair built by one of the small constructors below.
"""
from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

MAX_QUERY_VALUE = 4000  # characters; a 30 x 30 map needs 929


@dataclass(frozen=True)
class Field:
    """One setting in the URL: ``url`` key, settings ``key``, ``parse`` (str -> value) and ``format``."""

    url: str
    key: str
    parse: Callable[[str], object]
    format: Callable[[object], str]
    allowed: str  # said in the warning when a value is refused


def _number_text(x: float) -> str:
    # Shortest text that reads back as the same float: 0.1 -> "0.1", 2.0 -> "2".
    text = repr(float(x))
    return text[:-2] if text.endswith(".0") else text


def integer(url: str, key: str, low: int, high: int) -> Field:
    """An integer in ``[low, high]``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise ValueError("not an integer") from None
        if not low <= value <= high:
            raise ValueError("out of range")
        return value

    return Field(url, key, parse, lambda v: str(int(v)), f"an integer from {low} to {high}")


def number(url: str, key: str, low: float = -math.inf, high: float = math.inf) -> Field:
    """A finite number in ``[low, high]``."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise ValueError("not a number") from None
        if not math.isfinite(value):
            raise ValueError("not a finite number")
        if not low <= value <= high:
            raise ValueError("out of range")
        return value

    if math.isinf(low) and math.isinf(high):
        allowed = "a finite number"
    else:
        allowed = f"a number from {_number_text(low)} to {_number_text(high)}"
    return Field(url, key, parse, _number_text, allowed)


def flag(url: str, key: str) -> Field:
    """A yes/no setting written ``1`` or ``0``."""

    def parse(text: str) -> bool:
        if text not in ("0", "1"):
            raise ValueError("not 0 or 1")
        return text == "1"

    return Field(url, key, parse, lambda v: "1" if v else "0", "0 or 1")


def choice(url: str, key: str, options: Sequence) -> Field:
    """One of ``options`` (written as ``str(option)``, so numbers work too)."""
    by_text = {str(o): o for o in options}

    def parse(text: str) -> object:
        if text not in by_text:
            raise ValueError("not one of the choices")
        return by_text[text]

    return Field(url, key, parse, str, "one of " + ", ".join(by_text))


def choices(url: str, key: str, options: Sequence) -> Field:
    """Several of ``options``, comma-separated, in the order given, without repeats; may be empty."""
    by_text = {str(o): o for o in options}

    def parse(text: str) -> list:
        items = [t for t in text.split(",") if t] if text else []
        unknown = [t for t in items if t not in by_text]
        if unknown:
            raise ValueError(f"unknown choice '{safe(unknown[0])}'")
        if len(set(items)) != len(items):
            raise ValueError("a choice is repeated")
        return [by_text[t] for t in items]

    return Field(url, key, parse, lambda v: ",".join(str(x) for x in v),
                 "a comma-separated list of " + ", ".join(by_text))


def grid_map(url: str, key: str, max_rows: int = 30, max_cols: int = 30) -> Field:
    """A map, rows separated by ``/`` in the URL and by newlines in the setting (letters and digits only).

    Only the shape is checked here; which letters an environment accepts is
    the environment's business (the caller validates the map with it).
    """

    def parse(text: str) -> str:
        rows = text.split("/")
        if not all(rows) or len({len(r) for r in rows}) != 1:
            raise ValueError("rows must be non-empty and of equal length")
        if len(rows) > max_rows or len(rows[0]) > max_cols:
            raise ValueError(f"larger than {max_rows} x {max_cols}")
        if not all(r.isascii() and r.isalnum() for r in rows):
            raise ValueError("only letters and digits are allowed in a row")
        return "\n".join(rows)

    def fmt(value: object) -> str:
        return "/".join(row.strip() for row in str(value).strip().splitlines() if row.strip())

    return Field(url, key, parse, fmt, f"rows of letters separated by '/', at most {max_rows} x {max_cols}")


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        try:
            return float(a) == float(b)
        except (TypeError, ValueError):
            return False
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return list(a) == list(b)
    return a == b


def encode(values: Mapping[str, object], defaults: Mapping[str, object], fields: Iterable[Field]) -> dict[str, str]:
    """The query for ``values``: one entry per field whose value is present and differs from its default."""
    out: dict[str, str] = {}
    for field in fields:
        if field.key not in values:
            continue
        value = values[field.key]
        if field.key in defaults and _same(value, defaults[field.key]):
            continue
        out[field.url] = field.format(value)
    return out


def decode(query: Mapping[str, str], fields: Iterable[Field], known: Iterable[str] = ()) -> tuple[dict, list[str]]:
    """Settings from a query, and one warning per refused entry.

    Parameters
    ----------
    query : mapping of URL key -> text (the last value if a key was repeated)
    fields : the fields to read; entries of ``query`` for other keys are
        "unknown" unless listed in ``known`` (read by another decode step).

    Returns
    -------
    values : dict of settings key -> parsed value, for the accepted entries
    warnings : list of str, one sentence each, naming the URL key, e.g.
        ``"n=abc: not an integer (allowed: an integer from 1 to 1000000); n keeps its default"``.
        Plain text with every hostile part shortened to one line (:func:`safe`); show
        them through :func:`markdown`, which makes the whole sentence literal.
    """
    by_url = {f.url: f for f in fields}
    skip = set(known)
    values: dict[str, object] = {}
    warnings: list[str] = []
    for url_key, text in query.items():
        field = by_url.get(url_key)
        if field is None:
            if url_key not in skip:
                warnings.append(f"{safe(url_key)} is not a setting of this dashboard; ignored")
            continue
        if len(text) > MAX_QUERY_VALUE:
            warnings.append(f"{field.url} is longer than {MAX_QUERY_VALUE} characters (allowed: {field.allowed}); "
                            f"{field.url} keeps its default")
            continue
        try:
            values[field.key] = field.parse(text)
        except ValueError as exc:
            warnings.append(f"{field.url}={safe(text)}: {safe(str(exc), 200)} (allowed: {safe(field.allowed, 300)}); "
                            f"{field.url} keeps its default")
    return values, warnings


def safe(text: str, limit: int = 40) -> str:
    """A hostile key or value as one short line of plain text: shortened, non-printables written as escapes.

    Plain text, not markdown: a page shows it through :func:`markdown`.
    """
    text = str(text)
    text = text if len(text) <= limit else text[: limit - 1] + "…"
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in text)


# Every character that starts markdown, HTML, an entity, LaTeX or a Streamlit directive (":red[...]",
# ":material/...:"), and "@", the middle of an e-mail autolink.
_MARKUP = re.compile(r"([\\`*_{}\[\]()<>#+!|~$:@&])")
# Streamlit's markdown finds autolinks in the rendered text, after escapes are resolved ("http\\://x" is
# still linked): a word joiner (U+2060, invisible, not a space) inside "://", after "www" and after "@"
# breaks every autolink pattern, and the text reads the same.
WORD_JOINER = "\u2060"
_AUTOLINK = re.compile(r"(?i)(:)(?=//)|\b(www)(?=\.)|(@)")


def markdown(text: str) -> str:
    """``text`` as markdown that shows it literally: no link, image, HTML, emphasis or heading from it.

    Every markdown character is backslash-escaped, and an invisible word joiner
    keeps ``http://...``, ``www....`` and ``a@b.c`` from being linkified; line
    breaks and other non-printables become spaces (one line).  For any untrusted text
    (a URL token, a file name, an uploaded name or label) put in ``st.markdown``,
    ``st.caption``, ``st.warning``, ``st.error``, a widget label, ....
    """
    text = " ".join("".join(c if c.isprintable() else " " for c in str(text)).split())
    text = _AUTOLINK.sub(lambda m: m[0] + WORD_JOINER, text)
    text = _MARKUP.sub(r"\\\1", text)
    text = re.sub(r"^(\d+)\.", r"\1\\.", text)  # "1. x" would start an ordered list
    return re.sub(r"^([-=])", r"\\\1", text)  # "- x" a bullet list
