"""Names and values: suggestions for a mistyped key, the check of one value against its key, override text.

Type rules (documented contract):

* float keys accept ``int`` and ``float`` (converted to ``float``), never
  ``bool`` or ``str``; ``nan`` and ``inf`` are refused everywhere;
* int keys accept ``int`` and floats that are *exactly* integral (``12.0``
  becomes ``12``); ``2.5`` and ``bool`` are refused;
* bool keys accept only ``bool``; str keys accept only ``str``;
* optional keys also accept ``None`` (meaning "derived", see the key's doc).
"""

from __future__ import annotations

import difflib
import math
import numbers
from typing import Any

from .schema import DOTTED_KEYS, FAULT_KEYS, SCHEMA, ConfigError, Key

def suggest(word: str, candidates, prefix: str = "") -> str:
    """'; did you mean 'x'?' for the nearest candidate, or ''."""
    close = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return f"; did you mean '{prefix}{close[0]}'?" if close else ""


def _elsewhere(name: str) -> str:
    """'; did you mean 'a.name' or 'b.name'?' for sections holding key name."""
    homes = [d for d in DOTTED_KEYS if d.endswith("." + name)]
    return f"; did you mean {' or '.join(repr(h) for h in homes)}?" if homes else ""


def unknown_section(section: str) -> ConfigError:
    hint = suggest(section, SCHEMA) or _elsewhere(section)
    if not hint:
        hint = f"; sections are {', '.join(SCHEMA)}"
    return ConfigError(f"unknown section '{section}'{hint}")


def unknown_key(section: str, name: str) -> ConfigError:
    dotted = f"{section}.{name}"
    hint = suggest(name, SCHEMA[section], prefix=f"{section}.")
    hint = hint or _elsewhere(name) or suggest(dotted, DOTTED_KEYS)
    if not hint:
        hint = f"; keys of [{section}] are {', '.join(SCHEMA[section])}"
    return ConfigError(f"unknown key '{dotted}'{hint}")


def fault_name(dotted: str) -> tuple[int, str] | None:
    """``'fault.<i>.<key>'`` -> ``(i, key)`` checked against :data:`FAULT_KEYS`; None for any other name
    (``'fault'`` itself, the whole list, included)."""
    head, dot, rest = dotted.partition(".")
    if head != "fault" or not dot:
        return None
    index, dot, name = rest.partition(".")
    if not dot or not index.isdigit() or not name or "." in name:
        raise ConfigError(f"'{dotted}' is not a 'fault.<i>.<key>' name (i the fault's 0-based place in the "
                          f"[[fault]] list; keys are {', '.join(FAULT_KEYS)})")
    if name not in FAULT_KEYS:
        hint = suggest(name, FAULT_KEYS, prefix=f"fault.{index}.")
        raise ConfigError(f"unknown key '{dotted}'{hint or '; keys of [[fault]] are ' + ', '.join(FAULT_KEYS)}")
    return int(index), name


def key_of(dotted: str) -> Key:
    """The :class:`Key` of a dotted name: ``section.key``, or ``fault.<i>.key`` (ConfigError if unknown)."""
    fault = fault_name(dotted)
    if fault is not None:
        return FAULT_KEYS[fault[1]]
    section, name = split_dotted(dotted)
    return SCHEMA[section][name]


def split_dotted(dotted: str) -> tuple[str, str]:
    """``'a.b'`` -> ``('a', 'b')``, checked against the schema."""
    section, dot, name = dotted.partition(".")
    if not dot or not name or "." in name:
        hint = _elsewhere(dotted) or suggest(dotted, DOTTED_KEYS)
        raise ConfigError(f"'{dotted}' is not a 'section.key' name{hint}")
    if section not in SCHEMA:
        hint = suggest(dotted, DOTTED_KEYS)
        if hint:
            raise ConfigError(f"unknown key '{dotted}'{hint}")
        raise unknown_section(section)
    if name not in SCHEMA[section]:
        raise unknown_key(section, name)
    return section, name


# --------------------------------------------------------------------------
# Value checks


def _bad(dotted: str, value: Any, rule: str) -> ConfigError:
    return ConfigError(f"{dotted} = {short(value)!r}: {rule}")


class _Shown(str):
    """A value's text, shown without quotes in a message."""

    def __repr__(self) -> str:
        return str(self)


def short(value: Any, limit: int = 60) -> Any:
    """The value, or its repr cut to ``limit`` characters, for a one-line message."""
    if isinstance(value, _Shown):
        return value
    try:
        text = repr(value)
    except ValueError:  # an int too long to print
        return _Shown(f"<{type(value).__name__} too large to print>")
    return value if len(text) <= limit else _Shown(text[: limit - 3] + "...")


def coerce(dotted: str, key: Key, value: Any) -> Any:
    """Check one value against its key; return it converted to the key's kind."""
    if value is None:
        if key.optional:
            return None
        raise _bad(dotted, value, f"expected {_kind_word(key)}, got None")
    if key.kind is bool:
        if not isinstance(value, bool):
            raise _bad(dotted, value, f"expected true or false, got {type(value).__name__}")
        return value
    if key.kind is str:
        if not isinstance(value, str):
            raise _bad(dotted, value, f"expected a string, got {type(value).__name__}")
        if key.choices is not None and value not in key.choices:
            options = ", ".join(repr(c) for c in key.choices)
            hint = suggest(value, key.choices)
            raise _bad(dotted, value, f"must be one of {options}{hint}")
        return value
    number = _number(dotted, key, value)
    if not key.in_range(number):
        raise _bad(dotted, value, key.range_text())
    return number


def _kind_word(key: Key) -> str:
    """What a key expects, with its range: 'an integer (must be in [1, 64])'."""
    word = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}[key.kind]
    return f"{word} ({key.range_text()})" if key.range_text() else word


def _number(dotted: str, key: Key, value: Any) -> float | int:
    """A finite float or integral int for a numeric key."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise _bad(dotted, value, f"expected {_kind_word(key)}, got {type(value).__name__}")
    try:
        finite = math.isfinite(value)
    except OverflowError:  # an int beyond float range (TOML integers are unbounded)
        raise _bad(dotted, value, f"too large: expected {_kind_word(key)}") from None
    if not finite:
        raise _bad(dotted, value, "must be a finite number")
    if key.kind is float:
        return float(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    if float(value).is_integer():
        return int(value)
    raise _bad(dotted, value, f"expected {_kind_word(key)}")



_TRUE = {"true", "1", "yes", "on"}
_FALSE = {"false", "0", "no", "off"}


def parse_override(text: str) -> tuple[str, Any]:
    """``"section.key=value"`` -> ``("section.key", value)`` parsed by the key's kind."""
    dotted, eq, raw = text.partition("=")
    dotted, raw = dotted.strip(), raw.strip()
    if not eq or not dotted:
        raise ConfigError(f"bad override {text!r}: expected 'section.key=value'")
    return dotted, _parse_value(dotted, key_of(dotted), raw)


def _parse_value(dotted: str, key: Key, raw: str) -> Any:
    """Parse the text of one override value by the key's kind."""
    if key.optional and raw.lower() in ("none", "null"):
        return None
    if key.kind is str:
        if len(raw) >= 2 and raw[0] == raw[-1] and raw[0] in "'\"":
            return raw[1:-1]
        return raw
    if key.kind is bool:
        word = raw.lower()
        if word in _TRUE or word in _FALSE:
            return word in _TRUE
        raise _bad(dotted, raw, "expected true/false, 1/0 or yes/no")
    try:
        return int(raw) if key.kind is int and _looks_int(raw) else float(raw)
    except ValueError:
        raise _bad(dotted, raw, f"expected {_kind_word(key)}") from None


def _looks_int(raw: str) -> bool:
    try:
        int(raw)
    except ValueError:
        return False
    return True



def parse_vary(text: str) -> tuple[str, list]:
    """``"section.key=v1,v2,..."`` -> ``("section.key", [v1, v2, ...])``, each value parsed by the key's kind.

    The grammar of ``esail sweep --vary``. ConfigError names the text and what is wrong (no ``=``, an
    empty list or value, a value the key refuses).
    """
    dotted, eq, raw = text.partition("=")
    dotted = dotted.strip()
    if not eq or not dotted:
        raise ConfigError(f"bad --vary {text!r}: expected 'section.key=v1,v2,...'")
    items = [item.strip() for item in raw.split(",")]
    if not any(items):
        raise ConfigError(f"--vary {dotted}: the list of values is empty")
    if not all(items):
        raise ConfigError(f"--vary {dotted}={raw}: empty value in the list")
    key = key_of(dotted)
    return dotted, [_parse_value(dotted, key, item) for item in items]
