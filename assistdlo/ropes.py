"""The rope database ``data/ropes.toml``: physical properties of each rope.

Read by the synthetic scenes, the simulator and the calibration tool.

>>> from assistdlo.ropes import load_ropes
>>> load_ropes()["Blue"].EI_Nm2
0.0235
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

from assistdlo.errors import ConfigError, InputError, format_choices

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["DATA_DIR", "ROPES_FILE", "Rope", "data_dir", "get_rope", "load_ropes"]


def data_dir() -> Path:
    """The project's ``data/`` folder (``$ASSISTDLO_DATA`` overrides)."""
    env = os.environ.get("ASSISTDLO_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[1] / "data"


DATA_DIR = data_dir()
ROPES_FILE = DATA_DIR / "ropes.toml"

_REQUIRED = ("length_m", "mass_kg", "diameter_m", "lambda_kg_per_m", "EI_Nm2", "colour_rgb")


@dataclass(frozen=True)
class Rope:
    """One rope.

    Attributes
    ----------
    name : str
    length_m, mass_kg, diameter_m : float
        Total length (m), mass (kg), diameter (m).
    lambda_kg_per_m : float
        Linear mass density m / L (kg/m).
    EI_Nm2 : float
        Flexural rigidity (N m^2).
    colour_rgb : tuple[int, int, int]
        Dominant colour, 0-255.
    description : str
    """

    name: str
    length_m: float
    mass_kg: float
    diameter_m: float
    lambda_kg_per_m: float
    EI_Nm2: float
    colour_rgb: tuple[int, int, int]
    description: str = ""

    @property
    def radius_m(self) -> float:
        return 0.5 * self.diameter_m


def _parse(name: str, entry: dict, path: Path) -> Rope:
    missing = [k for k in _REQUIRED if k not in entry]
    if missing:
        raise ConfigError(f"{path}: rope [{name}] lacks field(s) {format_choices(missing)}")
    for key in _REQUIRED[:5]:
        v = entry[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
            raise ConfigError(f"{path}: rope [{name}] {key} must be a positive number, got {v!r}")
    rgb = entry["colour_rgb"]
    if (
        not isinstance(rgb, list)
        or len(rgb) != 3
        or not all(isinstance(c, int) and 0 <= c <= 255 for c in rgb)
    ):
        raise ConfigError(f"{path}: rope [{name}] colour_rgb must be 3 integers in 0-255, got {rgb!r}")
    return Rope(
        name=name,
        length_m=float(entry["length_m"]),
        mass_kg=float(entry["mass_kg"]),
        diameter_m=float(entry["diameter_m"]),
        lambda_kg_per_m=float(entry["lambda_kg_per_m"]),
        EI_Nm2=float(entry["EI_Nm2"]),
        colour_rgb=(int(rgb[0]), int(rgb[1]), int(rgb[2])),
        description=str(entry.get("description", "")),
    )


def load_ropes(path: str | Path | None = None) -> dict[str, Rope]:
    """All ropes of a rope file (default ``data/ropes.toml``), by name."""
    p = Path(path) if path is not None else ROPES_FILE
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise ConfigError(f"rope file {str(p)!r} does not exist") from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"rope file {str(p)!r} is not valid TOML: {err}") from err
    return {name: _parse(name, entry, p) for name, entry in data.items()}


def get_rope(name: str, path: str | Path | None = None) -> Rope:
    """One rope by name; the error lists the ropes the file has."""
    ropes = load_ropes(path)
    if name not in ropes:
        raise InputError(f"unknown rope {name!r}; valid ropes are {format_choices(ropes)}")
    return ropes[name]
