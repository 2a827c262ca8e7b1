"""The exceptions of odip: every one derives from :class:`OdipError`.

Errors raised by the Rust core carry ``field`` (the dotted name of the bad
value, e.g. ``"action.width"``, or ``None``) and, from a vector env,
``env_index`` (the sub-environment, or ``None``).
"""

from __future__ import annotations

__all__ = ["OdipError", "InvalidActionError", "InvalidConfigError", "StateError", "RenderError", "DetectorError"]


class OdipError(Exception):
    """Root of every odip exception."""

    field: str | None = None
    env_index: int | None = None


class InvalidActionError(OdipError, ValueError):
    """An action of the wrong shape, dtype or value; ``field`` names the bad element.

    Raised before the cell moves: the environment is unchanged and the next
    valid step behaves as if the bad one had never been sent.
    """


class InvalidConfigError(OdipError, ValueError):
    """A configuration keyword, reset option or argument the cell cannot use."""


class StateError(OdipError, RuntimeError):
    """A call out of order: ``step`` before ``reset`` or after the episode ended."""


class RenderError(OdipError, RuntimeError):
    """The renderer could not be opened or a frame failed.

    On a machine without a GPU install Mesa's ``mesa-vulkan-drivers``.
    """


class DetectorError(OdipError, ValueError):
    """A detector checkpoint, dataset or input :mod:`odip.detect` cannot use.

    ``field`` names the bad argument (``"model"``, ``"data_dir"``, ``"image"``,
    ``"supports"``, ``"category"``) or is ``None``. Missing files are reported here
    too, with the path in the message.
    """
