"""Vehicle presets as frozen dataclasses read from YAML."""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import yaml

from robotxr1_cli.errors import BadConfig

PRESETS_DIR = Path(__file__).parent / "presets"


@dataclass(frozen=True)
class VehicleParams:
    """A vehicle preset: mass (kg), inertia, axle distances (m), tyres (Pacejka B, C, D, E), actuator limits, size.

    See ``presets/nuc2.yaml`` for every field's unit.
    """

    name: str
    m: float
    I_z: float
    l_f: float
    l_r: float
    h_cg: float
    mu: float
    pacejka_front: tuple[float, float, float, float]
    pacejka_rear: tuple[float, float, float, float]
    steer_max: float
    steer_rate_max: float
    accel_max: float
    decel_max: float
    length: float
    width: float
    blend_v_center: float
    blend_v_width: float
    speed_gain: float
    steer_delay_s: float

    @property
    def wheelbase(self) -> float:
        return self.l_f + self.l_r


def load_vehicle(name_or_path: str = "nuc2") -> VehicleParams:
    """The named vehicle preset, or one read from a YAML path; BadConfig if not found or a key is missing or unknown."""
    path = Path(name_or_path)
    if not path.suffix:
        path = PRESETS_DIR / f"{name_or_path}.yaml"
    if not path.is_file():
        known = ", ".join(p.stem for p in PRESETS_DIR.glob("*.yaml"))
        raise BadConfig(f"vehicle preset '{name_or_path}' not found; known presets: {known}, or give a YAML file")
    raw = yaml.safe_load(path.read_text()) or {}
    names = {f.name for f in fields(VehicleParams)}
    unknown = set(raw) - names
    missing = names - set(raw)
    if unknown or missing:
        raise BadConfig(f"{path}: unknown keys {sorted(unknown)}, missing keys {sorted(missing)}")
    raw["pacejka_front"] = tuple(float(v) for v in raw["pacejka_front"])
    raw["pacejka_rear"] = tuple(float(v) for v in raw["pacejka_rear"])
    return VehicleParams(**raw)
