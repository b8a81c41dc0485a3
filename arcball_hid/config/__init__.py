"""The configuration: one TOML file -> frozen dataclasses, every key checked.

``loader`` reads and checks the files (config, profiles); ``quirks`` picks a
profile for a device by its USB ids and name (pure: it is handed the checked
``[match]`` tables).  The settings the pointer stage reads are its own
dataclasses (``arcball_hid.pointer.settings``); the loader builds them.
"""

from arcball_hid.config.loader import (
    BUILTIN_PROFILE_DIR,
    CONFIG_DIR,
    DEFAULT_CONFIG,
    DEVICE_KEYS,
    LOG_LEVELS,
    OUTPUT_KEYS,
    PROFILE_KEYS,
    TOP_KEYS,
    Config,
    DaemonConfig,
    DeviceConfig,
    OutputConfig,
    SpnavConfig,
    WebConfig,
    config_from_dict,
    find_profile,
    load_config,
    load_profile,
    parse_listen,
    profile_dirs,
    read_matches,
    read_profile_file,
    settings_docs,
)
from arcball_hid.pointer.settings import (
    AXIS_SETS,
    DRAG_MODES,
    ENCODER_FRAMES,
    ConstraintSettings,
    DragSettings,
    EncoderSettings,
    FilterSettings,
    PointerSettings,
)

__all__ = [
    "BUILTIN_PROFILE_DIR", "CONFIG_DIR", "DEFAULT_CONFIG", "DEVICE_KEYS", "LOG_LEVELS", "OUTPUT_KEYS", "OutputConfig", "PROFILE_KEYS",
    "TOP_KEYS", "Config", "DaemonConfig", "DeviceConfig", "WebConfig", "SpnavConfig", "parse_listen", "config_from_dict", "find_profile",
    "load_config",
    "load_profile", "profile_dirs", "read_matches", "read_profile_file", "settings_docs",
    "AXIS_SETS", "DRAG_MODES", "ENCODER_FRAMES", "ConstraintSettings", "DragSettings", "EncoderSettings",
    "FilterSettings", "PointerSettings",
]
