"""Terrain types (declared in `terrains/<type>.yaml`) and terrain spec strings `TYPE[:key=value,...]`.

A type YAML holds `params: {name: {range: [lo, hi], grid: step, default: x, easy: lo|hi}}` (numeric, the
curriculum moves them on the grid) or `{choices: [...], default: x}` (categorical, fixed by the spec), and
`options:` passed to the generator (cell_size, tile_size, friction, ...; checked against its signature).
"""

from __future__ import annotations

import inspect
import re
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import numpy as np

from legged_lbc import REPO_ROOT
from legged_lbc.config import ConfigError, load_config
from legged_lbc.terrain.generators import GENERATORS, Heightfield

TERRAINS_DIR = REPO_ROOT / "terrains"
SPEC_FORM = "TYPE[:key=value,...]"
SPEC_EXAMPLE = "'stairs:step_height=0.12,step_width=0.3'"
NON_TYPE_FILES = ("curriculum",)


@dataclass
class ParamDef:
    """One terrain parameter: numeric (range + grid) or categorical (choices)."""

    range: list[float] | None = None
    grid: float | None = None
    default: Any = None
    easy: Literal["lo", "hi"] = "lo"      # which end of the range is the easy one (curriculum start)
    choices: list[str] | None = None
    doc: str = ""

    @property
    def numeric(self) -> bool:
        return self.choices is None

    def check(self, where: str) -> None:
        if (self.choices is None) == (self.range is None):
            raise ConfigError(f"{where}: give either 'range' (numeric) or 'choices' (categorical)")
        if self.choices is not None:
            if self.default not in self.choices:
                raise ConfigError(f"{where}: default {self.default!r} is not one of {self.choices}")
            return
        if len(self.range) != 2 or not self.range[0] <= self.range[1]:
            raise ConfigError(f"{where}: range must be [lo, hi] with lo <= hi, got {self.range}")
        if self.grid is None or self.grid <= 0:
            raise ConfigError(f"{where}: numeric parameters need a positive 'grid' step, got {self.grid}")
        steps = (self.range[1] - self.range[0]) / self.grid
        if abs(steps - round(steps)) > 1e-6:
            raise ConfigError(f"{where}: range {self.range} is not a whole number of grid steps {self.grid}")
        if not isinstance(self.default, (int, float)) or not self.range[0] <= self.default <= self.range[1]:
            raise ConfigError(f"{where}: default {self.default!r} is outside range {self.range}")

    def grid_values(self) -> np.ndarray:
        """Grid values ordered from the easy end to the hard end."""
        lo, hi = self.range
        values = np.round(lo + self.grid * np.arange(int(round((hi - lo) / self.grid)) + 1), 10)
        return values if self.easy == "lo" else values[::-1].copy()


@dataclass
class TerrainTypeConfig:
    """Schema of `terrains/<type>.yaml`."""

    type: str
    generator: str = ""                   # key of generators.GENERATORS; defaults to `type`
    doc: str = ""
    params: dict[str, ParamDef] = field(default_factory=dict)
    options: dict[str, Any] = field(default_factory=dict)


class TerrainType:
    """A loaded terrain type: parameter declarations, generator and its options."""

    def __init__(self, cfg: TerrainTypeConfig, path: Path | str = "<dict>") -> None:
        self.name = cfg.type
        self.params = dict(cfg.params)
        self.options = dict(cfg.options)
        self.doc = cfg.doc
        gen_name = cfg.generator or cfg.type
        if gen_name not in GENERATORS:
            raise ConfigError(f"{path}: unknown generator '{gen_name}'; valid: {sorted(GENERATORS)}")
        self.generator = GENERATORS[gen_name]
        accepted = [p for p in inspect.signature(self.generator).parameters if p != "rng" and not p.startswith("_")]
        for name, p in self.params.items():
            if name not in accepted:
                raise ConfigError(f"{path}: parameter '{name}' is not an argument of generator '{gen_name}' "
                                  f"(accepted: {accepted})")
            p.check(f"{path}: params.{name}")
        for key in self.options:
            if key not in accepted or key in self.params:
                raise ConfigError(f"{path}: unknown option '{key}' for generator '{gen_name}'; "
                                  f"valid options: {[a for a in accepted if a not in self.params]}")

    @property
    def numeric_params(self) -> list[str]:
        return [n for n, p in self.params.items() if p.numeric]

    def defaults(self) -> dict[str, Any]:
        return {n: p.default for n, p in self.params.items()}

    def check_value(self, name: str, value: Any) -> Any:
        """Validate (and convert) one parameter value; raise ConfigError naming the range or choices."""
        if name not in self.params:
            raise ConfigError(f"terrain '{self.name}' has no parameter '{name}'; valid parameters: "
                              f"{', '.join(sorted(self.params)) or '(none)'}")
        p = self.params[name]
        if not p.numeric:
            if value not in p.choices:
                raise ConfigError(f"terrain '{self.name}' parameter '{name}'={value!r} must be one of {p.choices}")
            return value
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ConfigError(f"terrain '{self.name}' parameter '{name}' expects a number, got {value!r} "
                              f"(spec form {SPEC_FORM})") from None
        lo, hi = p.range
        if not (lo - 1e-9 <= value <= hi + 1e-9):
            raise ConfigError(f"terrain '{self.name}' parameter '{name}'={value:g} is outside its range [{lo:g}, {hi:g}]")
        return value

    def generate(self, rng: np.random.Generator, params: dict[str, Any] | None = None,
                 nominal_friction: bool = False) -> Heightfield:
        """Generate a tile with the defaults updated by `params` (validated). `nominal_friction`: the tile's
        friction is its distribution's mean (std 0; the same heights, as friction is drawn after them)."""
        full = self.defaults()
        for k, v in (params or {}).items():
            full[k] = self.check_value(k, v)
        options = self.options
        if nominal_friction:
            options = {**options, "friction": {**(options.get("friction") or {}), "std": 0.0}}
        return self.generator(rng, **full, **options)


def available_terrains(terrain_dir: str | Path | None = None) -> list[str]:
    """Names of the terrain types declared in `terrain_dir` (default `terrains/`)."""
    d = Path(terrain_dir) if terrain_dir is not None else TERRAINS_DIR
    return sorted(p.stem for p in d.glob("*.yaml") if p.stem not in NON_TYPE_FILES)


@lru_cache(maxsize=None)
def _load_type_cached(name: str, terrain_dir: str) -> TerrainType:
    path = Path(terrain_dir) / f"{name}.yaml"
    cfg = load_config(TerrainTypeConfig, path)
    if cfg.type != name:
        raise ConfigError(f"{path}: 'type: {cfg.type}' does not match the file name '{name}'")
    return TerrainType(cfg, path)


def load_terrain_type(name: str, terrain_dir: str | Path | None = None) -> TerrainType:
    """Load `terrains/<name>.yaml`; an unknown name lists the valid types."""
    d = Path(terrain_dir) if terrain_dir is not None else TERRAINS_DIR
    valid = available_terrains(d)
    if name not in valid:
        raise ConfigError(f"unknown terrain type '{name}'; valid types: {', '.join(valid)}")
    return _load_type_cached(name, str(d.resolve()))


_SPEC_RE = re.compile(r"^\s*([A-Za-z_]\w*)\s*(?::(.*))?$", re.S)
_KV_RE = re.compile(r"^\s*([A-Za-z_]\w*)\s*=\s*(\S(?:.*\S)?)\s*$")


@dataclass
class TerrainSpec:
    """A terrain type plus the parameters fixed by a spec string; the other numeric ones are free
    (the curriculum varies them; without a curriculum they take their YAML defaults)."""

    type: TerrainType
    fixed: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def parse(cls, text: str, terrain_dir: str | Path | None = None) -> "TerrainSpec":
        """Parse `"TYPE[:key=value,...]"`, e.g. `"hills:amplitude=1.0,roughness=0.03"` or `"flat"`."""
        def bad(why: str) -> ConfigError:
            return ConfigError(f"cannot parse terrain spec {text!r} ({why}); expected the form {SPEC_FORM}, "
                               f"e.g. {SPEC_EXAMPLE}")
        if not isinstance(text, str):
            raise bad("not a string")
        m = _SPEC_RE.match(text)
        if m is None:
            raise bad("no terrain type name")
        ttype = load_terrain_type(m.group(1), terrain_dir)
        fixed: dict[str, Any] = {}
        if m.group(2) is not None:
            if not m.group(2).strip():
                raise bad("nothing after ':'")
            for item in m.group(2).split(","):
                kv = _KV_RE.match(item)
                if kv is None:
                    raise bad(f"'{item.strip()}' is not key=value")
                key, value = kv.group(1), kv.group(2)
                if key in fixed:
                    raise bad(f"parameter '{key}' given twice")
                fixed[key] = ttype.check_value(key, value)
        return cls(ttype, fixed)

    @property
    def name(self) -> str:
        return self.type.name

    @property
    def free_params(self) -> list[str]:
        """Numeric parameters not fixed by the spec (the curriculum's dimensions)."""
        return [n for n in self.type.numeric_params if n not in self.fixed]

    def params(self, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
        """Defaults, then the spec's fixed values, then `overrides` (e.g. from the curriculum)."""
        out = {**self.type.defaults(), **self.fixed}
        for k, v in (overrides or {}).items():
            out[k] = self.type.check_value(k, v)
        return out

    def generate(self, rng: np.random.Generator, overrides: dict[str, Any] | None = None) -> Heightfield:
        return self.type.generate(rng, self.params(overrides))

    def __str__(self) -> str:
        if not self.fixed:
            return self.name
        return self.name + ":" + ",".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                                          for k, v in self.fixed.items())
