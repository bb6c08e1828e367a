"""Typed errors. Every input error names the file, the record and the field it is about.

The CLI prints ``str(error)`` on one line and exits with code 2 for any :class:`HipadInputError`.
"""

from __future__ import annotations

import errno

#: OSErrors that say an output cannot be written (a full disk, a quota, a read-only or forbidden folder, a failing
#: device): bad environment, not a bug, so they become one line naming the output.
OUTPUT_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EIO})
#: OSErrors about the machine or the paths the user gave (the above, plus a missing file, a folder where a file
#: was expected, a name too long, ...): the CLI prints one line naming the path. Others (EBADF, EINVAL, ...) point
#: at the code and keep their traceback.
ENVIRONMENT_ERRNOS = OUTPUT_ERRNOS | frozenset({errno.ENAMETOOLONG, errno.EISDIR, errno.ENOTDIR, errno.EEXIST,
                                                errno.EMFILE, errno.EFBIG, errno.ENOENT})


class HipadError(Exception):
    """Base class of every error the toolkit raises on purpose."""


class HipadInputError(HipadError, ValueError):
    """Bad input: a file, a record in it, or a field of that record is wrong.

    ``file``, ``record`` and ``field`` are kept as attributes so that callers (the conversion driver, tests) can
    report or match them; the message joins them as ``file: record: field: reason``.
    """

    def __init__(self, reason: str, *, file: str = "", record: str = "", field: str = "") -> None:
        self.reason = reason
        self.file = str(file)
        self.record = str(record)
        self.field = str(field)
        parts = [p for p in (self.file, f"record {self.record}" if self.record else "",
                             f"field {self.field}" if self.field else "") if p]
        super().__init__(": ".join([*parts, reason]) if parts else reason)


class ClipValidationError(HipadInputError):
    """A :class:`hipad_data.clip.Clip` (or one of its parts) violates the data model."""


class CacheError(HipadInputError):
    """A clip cache on disk is unreadable, inconsistent or of an unknown schema version."""


class ConversionError(HipadError):
    """A conversion run stopped because a clip failed (and ``--keep-going`` was not given).

    ``detail`` holds the traceback when the failure was a bug rather than bad input; ``report`` the run's report.
    """

    def __init__(self, message: str, *, detail: str = "", report: object = None) -> None:
        super().__init__(message)
        self.detail = detail
        self.report = report


class MissingDependencyError(HipadInputError):
    """An optional dependency (an extra of the package) that this input or option needs is not installed.

    A subclass of :class:`HipadInputError` so that the CLI prints it as one line with exit code 2: the command
    line asked for something this installation cannot do, and the message says which extra to install.
    """
