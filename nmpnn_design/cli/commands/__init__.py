"""Subcommands of the ``nmpnn-design`` CLI, one module each (see :mod:`nmpnn_design.cli`)."""

__all__ = []
