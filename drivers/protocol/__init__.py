"""The turretd device protocol: one catalogue (``turretd.dbc``), codecs derived from it."""

from .catalogue import (AXES_MAX, DEVICE_KINDS, MODE_CURRENT, MODE_OFF, MODE_VOLTAGE, Catalogue,
                        FrameError, catalogue, dbc_path)
from .crc import crc8_sae_j1850

__all__ = ["AXES_MAX", "DEVICE_KINDS", "MODE_CURRENT", "MODE_OFF", "MODE_VOLTAGE", "Catalogue",
           "FrameError", "catalogue", "crc8_sae_j1850", "dbc_path"]
