"""Typed configuration: one schema (:mod:`.schema`), one loader (:mod:`.load`), overrides (:mod:`.overrides`)."""

from .load import available_presets, config_dir, load_hil, load_motor, load_turret, load_turret_file
from .schema import (AdaptiveConfig, AxisConfig, ControlConfig, DriverConfig, EncoderConfig,
                     GainsConfig, GyroConfig, KalmanConfig, MechanicsConfig, MotorConfig,
                     RateLoopConfig, ShipConfig, TurretConfig)

__all__ = [
    "AdaptiveConfig", "AxisConfig", "ControlConfig", "DriverConfig", "EncoderConfig",
    "GainsConfig", "GyroConfig", "KalmanConfig", "MechanicsConfig", "MotorConfig",
    "RateLoopConfig", "ShipConfig", "TurretConfig", "available_presets", "config_dir",
    "load_hil", "load_motor", "load_turret", "load_turret_file",
]
