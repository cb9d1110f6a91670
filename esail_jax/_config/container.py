"""The :class:`Config` container (immutable, validated on construction), and loading one from TOML."""

from __future__ import annotations

import tomllib
from collections.abc import Iterator, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import tomli_w

from .rules import fault_keys_given, resolve, warnings_of
from .schema import DOTTED_KEYS, SCHEMA, ConfigError
from .values import fault_name, parse_override, short, split_dotted, unknown_key, unknown_section



class Section(Mapping):
    """A read-only namespace of one section's resolved values."""

    __slots__ = ("_name", "_values")

    def __init__(self, name: str, values: Mapping[str, Any]):
        object.__setattr__(self, "_name", name)
        object.__setattr__(self, "_values", MappingProxyType(dict(values)))

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            return self._values[name]
        except KeyError:
            if self._name.startswith("fault."):
                raise AttributeError(f"unknown key '{self._name}.{name}'") from None
            raise AttributeError(str(unknown_key(self._name, name))) from None

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"{self._name} is read-only; use Config.replace")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"{self._name} is read-only")

    def __getitem__(self, name: str) -> Any:
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __dir__(self):
        return list(self._values)

    def __repr__(self) -> str:
        body = ", ".join(f"{k}={v!r}" for k, v in self._values.items())
        return f"{self._name}({body})"

    def __reduce__(self):
        return (Section, (self._name, dict(self._values)))


class Config:
    """An immutable, validated E-sail configuration.

    ``Config(main_tether={"length": 100.0})``: each keyword is a section given
    as a dict; unspecified keys take their defaults. ``fault`` is a list of
    dicts (TOML's ``[[fault]]``), and ``cfg.fault`` a tuple of sections.
    Raises ConfigError.
    """

    __slots__ = ("_sections",)

    def __init__(self, **sections: Any):
        values = resolve(sections)
        faults = tuple(Section(f"fault.{i}", f) for i, f in enumerate(values.pop("fault")))
        made = {name: Section(name, v) for name, v in values.items()}
        object.__setattr__(self, "_sections", MappingProxyType({**made, "fault": faults}))

    def __getattr__(self, name: str) -> Section:
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            return self._sections[name]
        except KeyError:
            raise AttributeError(str(unknown_section(name))) from None

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("Config is immutable; use replace() or with_overrides()")

    def __delattr__(self, name: str) -> None:
        raise AttributeError("Config is immutable")

    def __dir__(self):
        return [*SCHEMA, *(m for m in type(self).__dict__ if not m.startswith("_"))]

    def __getitem__(self, dotted: str) -> Any:
        """The value of a dotted key, e.g. ``cfg["main_tether.length"]`` or ``cfg["fault.0.time"]``."""
        try:
            fault = fault_name(dotted)
            if fault is not None:
                return self._fault(*fault)
            section, name = split_dotted(dotted)
        except ConfigError as err:
            raise KeyError(str(err)) from None
        return self._sections[section][name]

    def _fault(self, index: int, name: str) -> Any:
        faults = self._sections["fault"]
        if index >= len(faults):
            raise ConfigError(f"fault.{index}.{name}: the configuration has {len(faults)} fault(s)")
        return faults[index][name]

    def __contains__(self, dotted: object) -> bool:
        if not isinstance(dotted, str):
            return False
        try:
            fault = fault_name(dotted)
        except ConfigError:
            return False
        return dotted in DOTTED_KEYS if fault is None else fault[0] < len(self._sections["fault"])

    def _items(self) -> tuple[tuple[str, Any], ...]:
        plain = tuple((f"{s}.{k}", v) for s, sec in self._sections.items() if s != "fault" for k, v in sec.items())
        return plain + tuple((f"{sec._name}.{k}", v) for sec in self._sections["fault"] for k, v in sec.items())

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Config):
            return NotImplemented
        return self._items() == other._items()

    def __hash__(self) -> int:
        return hash(self._items())

    def __repr__(self) -> str:
        changed = self._changed()
        body = ", ".join(f"{s}={v!r}" for s, v in changed.items())
        return f"Config({body})"

    def __reduce__(self):
        return (_rebuild, (self._nested(),))

    def _changed(self) -> dict[str, dict[str, Any]]:
        """The values that differ from the defaults, by section."""
        changed: dict[str, Any] = {}
        for dotted, value in self._items():
            section, name = dotted.split(".")[0], dotted.split(".")[-1]
            if section != "fault" and value != SCHEMA[section][name].default:
                changed.setdefault(section, {})[name] = value
        if self._sections["fault"]:
            changed["fault"] = [fault_keys_given(sec) for sec in self._sections["fault"]]
        return changed

    def _nested(self) -> dict[str, Any]:
        nested: dict[str, Any] = {s: dict(sec) for s, sec in self._sections.items() if s != "fault"}
        nested["fault"] = [fault_keys_given(sec) for sec in self._sections["fault"]]
        return nested

    def replace(self, **changes: Any) -> Config:
        """A new validated Config with dotted keys and/or sections changed.

        ``cfg.replace(**{"main_tether.length": 5.0})`` or
        ``cfg.replace(main_tether={"length": 5.0})`` (merged into the section).
        """
        nested = self._nested()
        for name, value in changes.items():
            fault = fault_name(name)
            if fault is not None:
                self._fault(*fault)  # it exists
                entry = nested["fault"][fault[0]]
                entry[fault[1]] = value
                for other in {"distance": ("element", "fraction"), "element": ("distance",),
                              "fraction": ("distance",)}.get(fault[1], ()):
                    entry.pop(other, None)  # a cut's place is given one way
                continue
            if "." in name:
                section, key = split_dotted(name)
                nested[section][key] = value
                continue
            if name == "fault":
                nested["fault"] = value
                continue
            if name not in SCHEMA:
                raise unknown_section(name)
            if not isinstance(value, Mapping):
                raise ConfigError(
                    f"section '{name}' must be given as a dict, got {type(value).__name__} {short(value)!r}"
                )
            nested[name].update(value)
        return Config(**nested)

    def with_overrides(self, overrides) -> Config:
        """A new Config from ``"section.key=value"`` strings (command-line style)."""
        changes: dict[str, Any] = {}
        for text in overrides:
            dotted, value = parse_override(text)
            changes[dotted] = value
        return self.replace(**changes)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Nested plain dict of all values; unset optional keys (None) omitted."""
        out: dict[str, Any] = {}
        for section, sec in self._sections.items():
            if section == "fault":
                continue
            kept = {k: v for k, v in sec.items() if v is not None}
            if kept:
                out[section] = kept
        if self._sections["fault"]:
            out["fault"] = [fault_keys_given(sec) for sec in self._sections["fault"]]
        return out

    def to_toml(self) -> str:
        """The resolved config as TOML text; ``load_config_text`` reads it back."""
        return tomli_w.dumps(self.to_dict())

    def sections(self) -> Mapping[str, Section]:
        """Section name -> its resolved values (the ``v[section][key]`` the rules read)."""
        return self._sections

    def warnings(self) -> list[str]:
        """Implausible but valid settings, as sentences (the :data:`~.rules.WARNINGS` that apply)."""
        return warnings_of(self._sections)


def _rebuild(nested: dict[str, dict[str, Any]]) -> Config:
    return Config(**nested)




def load_config_text(text: str, source: str = "<string>") -> Config:
    """A Config from TOML text; TOML syntax errors become ConfigError."""
    try:
        data = tomllib.loads(text)
    except ValueError as err:  # TOMLDecodeError, or an integer too long to convert
        raise ConfigError(f"{source}: invalid TOML: {err}") from None
    return Config(**data)


def load_config(path: str | Path) -> Config:
    """A Config from a TOML file. Raises OSError if unreadable, else ConfigError."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not a UTF-8 TOML file ({err.reason} at byte {err.start})") from None
    return load_config_text(text, source=str(path))


def default_config() -> Config:
    """The paper's default case (Table 1)."""
    return Config()

