"""Simulator checks of exported asset folders: MuJoCo load, joint sweeps, dynamics; PyBullet load.

:func:`validate_asset` gathers every problem of one folder into an
:class:`AssetReport` instead of stopping at the first.
"""

from artiaug.validate.report import AssetReport, Check, Penetration, ValidateConfig
from artiaug.validate.run import validate_asset

__all__ = ["AssetReport", "Check", "Penetration", "ValidateConfig", "validate_asset"]
