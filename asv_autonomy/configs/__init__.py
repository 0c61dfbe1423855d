"""Shipped configuration files (node.toml: the default node config)."""
