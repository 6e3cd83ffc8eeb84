"""The project's exception types. The CLI turns :class:`InputError` into one ``error:`` line, exit 2."""

from __future__ import annotations

from pathlib import Path


class LdynoError(Exception):
    """Base class of every error ldyno raises on purpose."""


class InputError(LdynoError):
    """Bad usage or bad input: a missing/malformed file, inconsistent data, a refused output folder.

    ``path`` (optional) is the file or folder at fault; ``str()`` gives ``"<path>: <what>"``.
    """

    def __init__(self, message: str, path: str | Path | None = None):
        self.path = None if path is None else str(path)
        self.message = message
        super().__init__(f"{self.path}: {message}" if self.path else message)


class ImageDecodeError(InputError):
    """An image file that exists but does not decode (empty, truncated, not an image). ``run`` skips such a
    frame with a warning (unless ``--strict``); everywhere else it is an ordinary :class:`InputError`."""
