"""Packaged scenario presets (TOML files); list them with ``swarmfly presets``."""
