"""Drivers (`ray job submit` entry points), the `ela` command line, and config presets."""
