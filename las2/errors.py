"""Exceptions that the CLI turns into one clear line on stderr (exit code 2)."""

from __future__ import annotations


class Las2Error(Exception):
    """Base class for errors caused by the user's input (bad file, bad size, bad option).

    The CLI prints ``las2: error: <message>`` on stderr and exits with status 2, without a traceback.
    Library users can catch it like any exception.
    """


class InputError(Las2Error, ValueError):
    """An input image, pair or option is invalid (sizes differ, too small, unreadable, ...)."""


class CheckpointError(Las2Error, RuntimeError):
    """A checkpoint cannot be loaded into the requested model (wrong variant, missing keys, ...)."""


class DatasetError(Las2Error, RuntimeError):
    """A dataset root or file is missing or corrupt; the message names the file or the expected layout."""
