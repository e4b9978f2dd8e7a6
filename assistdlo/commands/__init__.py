"""Subcommands of the ``assistdlo`` CLI, one module each (see :mod:`assistdlo.cli`)."""
