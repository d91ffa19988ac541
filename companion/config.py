"""Typed reading of the project's TOML files (vehicles, gains, scenarios, missions).

Every bad value raises :class:`ConfigError` naming the file, the dotted key and what was
expected, so a user can fix the file without reading our code.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """A configuration file is missing a key or holds a value that breaks a rule."""

    def __init__(self, path: str | Path, key: str, expected: str, got: object = None) -> None:
        self.path = str(path)
        self.key = key
        self.expected = expected
        got_text = "" if got is None else f" (got {got!r})"
        super().__init__(f"{self.path}: key '{key}': expected {expected}{got_text}")


_MISSING = object()


class Table:
    """A TOML table with the file path and key prefix it came from, for precise errors."""

    def __init__(self, data: dict[str, Any], path: str | Path, prefix: str = "") -> None:
        self.data = data
        self.path = str(path)
        self.prefix = prefix

    @classmethod
    def load(cls, path: str | Path) -> Table:
        p = Path(path)
        try:
            with p.open("rb") as fh:
                data = tomllib.load(fh)
        except FileNotFoundError:
            raise ConfigError(p, "<file>", "an existing TOML file", "not found") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(p, "<file>", "valid TOML", str(exc)) from None
        return cls(data, p)

    def key(self, name: str) -> str:
        return f"{self.prefix}{name}"

    def error(self, name: str, expected: str, got: object = None) -> ConfigError:
        return ConfigError(self.path, self.key(name), expected, got)

    def has(self, name: str) -> bool:
        return name in self.data

    def _get(self, name: str, default: Any) -> Any:
        if name in self.data:
            return self.data[name]
        if default is _MISSING:
            raise self.error(name, "a value (the key is missing)")
        return default

    def table(self, name: str, optional: bool = False) -> Table:
        value = self.data.get(name, _MISSING)
        if value is _MISSING:
            if optional:
                return Table({}, self.path, f"{self.key(name)}.")
            raise self.error(name, "a table (the key is missing)")
        if not isinstance(value, dict):
            raise self.error(name, "a table", value)
        return Table(value, self.path, f"{self.key(name)}.")

    def tables(self, name: str) -> Iterator[Table]:
        value = self.data.get(name, _MISSING)
        if value is _MISSING:
            raise self.error(name, "an array of tables (the key is missing)")
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.error(name, "an array of tables ([[...]])", value)
        for i, v in enumerate(value):
            yield Table(v, self.path, f"{self.key(name)}[{i}].")

    def number(
        self,
        name: str,
        default: Any = _MISSING,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        hi_open: bool = False,
    ) -> float:
        value = self._get(name, default)
        return self._check_number(name, value, positive, nonnegative, lo, hi, lo_open, hi_open)

    def _check_number(
        self,
        name: str,
        value: Any,
        positive: bool,
        nonnegative: bool,
        lo: float | None,
        hi: float | None,
        lo_open: bool,
        hi_open: bool,
    ) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(name, "a number", value)
        x = float(value)
        if not math.isfinite(x):
            raise self.error(name, "a finite number", value)
        if positive and not x > 0.0:
            raise self.error(name, "a positive number (> 0)", value)
        if nonnegative and x < 0.0:
            raise self.error(name, "a non-negative number (>= 0)", value)
        if lo is not None and (x < lo or (lo_open and x == lo)):
            raise self.error(name, f"a number {'>' if lo_open else '>='} {lo}", value)
        if hi is not None and (x > hi or (hi_open and x == hi)):
            raise self.error(name, f"a number {'<' if hi_open else '<='} {hi}", value)
        return x

    def integer(self, name: str, default: Any = _MISSING, *, lo: int | None = None,
                hi: int | None = None) -> int:
        value = self._get(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, "an integer", value)
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.error(name, f"an integer in [{lo}, {hi}]", value)
        return int(value)

    def boolean(self, name: str, default: Any = _MISSING) -> bool:
        value = self._get(name, default)
        if not isinstance(value, bool):
            raise self.error(name, "true or false", value)
        return value

    def string(self, name: str, default: Any = _MISSING, *, choices: Sequence[str] | None = None) -> str:
        value = self._get(name, default)
        if not isinstance(value, str):
            raise self.error(name, "a string", value)
        if choices is not None and value not in choices:
            raise self.error(name, "one of " + ", ".join(repr(c) for c in choices), value)
        return value

    def vector(
        self,
        name: str,
        length: int,
        default: Any = _MISSING,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        hi_open: bool = False,
        broadcast: bool = False,
    ) -> tuple[float, ...]:
        """A list of `length` numbers; with `broadcast`, one number stands for all of them."""
        value = self._get(name, default)
        if broadcast and isinstance(value, int | float) and not isinstance(value, bool):
            value = [value] * length
        if not isinstance(value, list | tuple) or len(value) != length:
            what = f"a list of {length} numbers" + (" or one number" if broadcast else "")
            raise self.error(name, what, value)
        out = []
        for i, v in enumerate(value):
            out.append(
                self._check_number(f"{name}[{i}]", v, positive, nonnegative, lo, hi, lo_open, hi_open)
            )
        return tuple(out)

    def unknown_keys(self, allowed: Sequence[str]) -> None:
        """Reject keys we do not know: a typo must not silently fall back to a default."""
        for k in self.data:
            if k not in allowed:
                raise self.error(k, "a known key: " + ", ".join(sorted(allowed)), "unknown key")
