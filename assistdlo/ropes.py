"""The rope database ``data/ropes.toml``: physical properties of each rope.

Read by the synthetic scenes, the simulator and the calibration tool.

>>> from assistdlo.ropes import load_ropes
>>> load_ropes()["Blue"].EI_Nm2
0.0235
"""

from __future__ import annotations

import importlib.resources
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from assistdlo.errors import ConfigError, InputError, format_choices
from assistdlo.files import atomic_write_text

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["DATA_DIR", "ROPES_FILE", "Rope", "data_dir", "get_rope", "load_ropes", "save_rope"]


def data_dir() -> Path:
    """The bundled data folder, the package ``assistdlo.data`` (``$ASSISTDLO_DATA`` overrides).

    In a checkout it is the repository's ``data/`` (found through the editable install); in a
    wheel it is installed inside the package, so it is found wherever the package is.
    """
    env = os.environ.get("ASSISTDLO_DATA")
    if env:
        return Path(env)
    try:
        root = importlib.resources.files("assistdlo.data")
    except ModuleNotFoundError as err:
        raise ConfigError(
            "the bundled data (package assistdlo.data) is not installed: install AssistDLO with "
            "'pip install .' or 'make install', or set ASSISTDLO_DATA to a copy of its data/ "
            "folder") from err
    return Path(str(root))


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
    except OSError as err:
        raise ConfigError(f"rope file {str(p)!r} cannot be read: {err.strerror or err}") from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"rope file {str(p)!r} is not valid TOML: {err}") from err
    return {name: _parse(name, entry, p) for name, entry in data.items()}


def get_rope(name: str, path: str | Path | None = None) -> Rope:
    """One rope by name; the error lists the ropes the file has."""
    ropes = load_ropes(path)
    if name not in ropes:
        raise InputError(f"unknown rope {name!r}; valid ropes are {format_choices(ropes)}")
    return ropes[name]


def _entry(rope: Rope) -> dict:
    entry = {
        "length_m": float(rope.length_m),
        "mass_kg": float(rope.mass_kg),
        "diameter_m": float(rope.diameter_m),
        "lambda_kg_per_m": float(rope.lambda_kg_per_m),
        "EI_Nm2": float(rope.EI_Nm2),
        "colour_rgb": [int(c) for c in rope.colour_rgb],
    }
    if rope.description:
        entry["description"] = str(rope.description)
    return entry


def save_rope(rope: Rope, path: str | Path | None = None) -> Path:
    """Add or update one rope in a rope file (default ``data/ropes.toml``), atomically.

    The other entries (in their order) and the file's leading comment block are
    kept; comments inside the tables are not (the file is re-serialised with
    ``tomli_w``). The new entry is validated like :func:`load_ropes` would
    before anything is written. A missing file is created.

    Returns
    -------
    Path
        The file written.
    """
    import tomli_w

    p = Path(path) if path is not None else ROPES_FILE
    if not isinstance(rope.name, str) or not rope.name.strip():
        raise InputError(f"rope name must be a non-empty string, got {rope.name!r}")
    entry = _entry(rope)
    _parse(rope.name, entry, p)  # same checks as on reading
    text = p.read_text(encoding="utf-8") if p.exists() else ""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"rope file {str(p)!r} is not valid TOML: {err}") from err
    header = []
    for line in text.splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            break
        header.append(line)
    while header and not header[-1].strip():
        header.pop()
    data[rope.name] = entry
    # tomli_w writes every array one item per line; keep short number lists inline.
    body = re.sub(
        r"\[\n((?:\s+-?[\d.eE+-]+,\n)+)\]",
        lambda m: "[" + ", ".join(v.strip().rstrip(",") for v in m.group(1).splitlines()) + "]",
        tomli_w.dumps(data),
    )
    atomic_write_text(p, ("\n".join(header) + "\n\n" if header else "") + body)
    return p
