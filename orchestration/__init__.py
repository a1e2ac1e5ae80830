"""Drivers (`ray job submit` entry points), the `ela` command line, and config presets."""

# Before anything of this package imports ray: ela.platform.cluster sets RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER
# at import, so that the `ela` command and every driver keep Ray on 127.0.0.1 (see its docstring).
import ela.platform.cluster  # noqa: F401
