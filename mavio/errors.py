"""One error hierarchy for the MAVLink plumbing (URLs, key files, links).

Each class keeps the builtin base its raise sites had before ``mavio`` existed, so ``except OSError`` /
``except ValueError`` around them still match:

- :class:`MavioError` - everything raised here.
- :class:`LinkError` (``OSError``) - a link that cannot be opened or used (the ground station's
  ``open_link``, the joystick's socket). Parent of the two below: a bad URL or key file is also a link
  that cannot be opened (the ground station always raised ``LinkError`` for both).
- :class:`UrlError` (``LinkError`` and ``ValueError``) - a link URL that does not parse, or names a
  link type its user does not take (``sim --out``, ``netem`` and ``joystick --to`` raised ValueError).
- :class:`KeyFileError` (``LinkError`` and ``ValueError``) - a signing key file that cannot be used;
  its message never contains key material (the simulator raised a ValueError).
"""

from __future__ import annotations


class MavioError(Exception):
    """Base of every error raised by :mod:`mavio`."""


class LinkError(MavioError, OSError):
    """A link that cannot be opened or used (URL, key file or transport)."""


class UrlError(LinkError, ValueError):
    """A link URL that cannot be parsed or is not accepted here; the message names the URL."""


class KeyFileError(LinkError, ValueError):
    """A signing key file that cannot be used (the message never contains key material)."""
