"""Exception classes of ppsr_ros: one per boundary, each printed by the commands as one line.

``ppsr`` exits with status 2 on :class:`UsageError` (bad arguments) and 1 on the others (bad data).
"""

from __future__ import annotations

import struct
import tokenize
import zipfile
import zlib

__all__ = ['DAMAGED_NPZ', 'BagError', 'ModelError', 'PpsrError', 'UsageError', 'one_line']

#: What numpy and zipfile raise on a damaged ``.npz`` archive. A flipped bit in an array's header
#: reaches numpy's header parser, which raises tokenize's and the compiler's errors too, and one in a
#: member's flags makes zipfile say it is encrypted (RuntimeError).
DAMAGED_NPZ = (OSError, ValueError, zipfile.BadZipFile, EOFError, zlib.error, struct.error, KeyError,
               UnicodeDecodeError, RuntimeError, tokenize.TokenError, SyntaxError)


class PpsrError(Exception):
    """Base class of every error ppsr_ros raises on bad input."""

    exit_status = 1


class UsageError(PpsrError):
    """A command-line value or path that cannot be used (exit status 2)."""

    exit_status = 2


class BagError(PpsrError):
    """A bag that cannot be read, written or used (names the file and what is wrong)."""


class ModelError(PpsrError):
    """A model file that cannot be loaded or does not fit what it is asked to do."""


def one_line(text: object, limit: int = 400) -> str:
    """``text`` on one line (library messages, e.g. YAML's, span several), at most ``limit`` characters."""
    flat = ' '.join(str(text).split())
    return flat if len(flat) <= limit else flat[: limit - 3] + '...'
