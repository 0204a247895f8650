"""Errors a user can act on; the CLI prints each as one line and exits with code 2.

Kept free of heavy imports so that ``fleet --help`` stays fast.
"""

from __future__ import annotations


class RunError(RuntimeError):
    """A run folder, checkpoint or model cannot be used (the message is one line)."""
