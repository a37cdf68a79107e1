"""Applying command-line overrides to a turret configuration (CLI > file > defaults)."""

from __future__ import annotations

import msgspec

from ..errors import ConfigError
from .load import load_motor
from .schema import ShipConfig, TurretConfig

# The paper's simulation 3: sea state "5-6" at 18 kn. Heading: bow-quartering seas (ours).
DEFAULT_SHIP_SPEED_KN = 18.0
DEFAULT_SHIP_HEADING_DEG = 135.0


def with_overrides(cfg: TurretConfig, *, motor: str | None = None, period_s: float | None = None,
                   sea_state: float | None = None, seed: int | None = None,
                   coupling: str | None = None) -> TurretConfig:
    """A copy of ``cfg`` with the given values replaced; validated like a file."""
    replace = msgspec.structs.replace
    if motor is not None:
        m = load_motor(motor, "--motor")
        cfg = replace(cfg, axes={n: replace(a, motor=m) for n, a in cfg.axes.items()})
    if period_s is not None:
        if not 0 < period_s <= 0.1:
            raise ConfigError("--period", f"must be in (0, 100 ms], got {period_s} s")
        substeps = max(1, round(cfg.physics_rate_hz * period_s))
        cfg = replace(cfg, period_s=period_s, physics_rate_hz=substeps / period_s)
    if sea_state is not None or coupling is not None:
        base = cfg.ship or ShipConfig(sea_state=0.0, speed_kn=DEFAULT_SHIP_SPEED_KN,
                                      heading_deg=DEFAULT_SHIP_HEADING_DEG)
        if sea_state is not None and not 0 <= sea_state <= 9:
            raise ConfigError("--sea-state", f"must be within 0..9, got {sea_state}")
        base = replace(base, **({"sea_state": sea_state} if sea_state is not None else {}),
                       **({"coupling": coupling} if coupling is not None else {}))
        cfg = replace(cfg, ship=base)
    if seed is not None:
        if seed < 0:
            raise ConfigError("--seed", f"must be >= 0, got {seed}")
        cfg = replace(cfg, seed=seed)
    # Round-trip through the schema so that every override meets the same checks as a file.
    try:
        return msgspec.convert(msgspec.to_builtins(cfg), TurretConfig)
    except msgspec.ValidationError as err:
        raise ConfigError("(override)", str(err)) from err
