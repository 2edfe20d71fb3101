"""Configuration: TOML files in configs/ read into validated, typed values (SPEC 7)."""

from common.config.loader import ConfigError, ConfigFile, Section, apply_overrides

DEFAULT_CONFIG = "configs/default.toml"

__all__ = ["DEFAULT_CONFIG", "ConfigError", "ConfigFile", "Section", "apply_overrides"]
