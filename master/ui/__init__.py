"""The operator web page (Viser): 3D view, top views, error plot, status and controls.

Public API for the master process::

    from master.ui import Command, CommandQueue, LinkStatus, OperatorUI, UiConfig, UiSnapshot
"""

from master.ui.app import CAMERA_MODES, HOTKEYS, CommandQueue, OperatorUI, RenderStats
from master.ui.config import UiConfig
from master.ui.snapshot import COMMAND_NAMES, PILOT_SOURCES, Command, LinkStatus, UiSnapshot

__all__ = [
    "CAMERA_MODES",
    "COMMAND_NAMES",
    "HOTKEYS",
    "PILOT_SOURCES",
    "Command",
    "CommandQueue",
    "LinkStatus",
    "OperatorUI",
    "RenderStats",
    "UiConfig",
    "UiSnapshot",
]
