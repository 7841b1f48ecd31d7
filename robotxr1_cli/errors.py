"""Domain errors. The CLI turns each into one red line and exit code 1.

Every message names the problem and the fix; nothing here formats for a
terminal.
"""


class RxrError(Exception):
    """Base of every error rxr raises on purpose."""


class TrackNotFound(RxrError):
    pass


class BadTrack(RxrError):
    pass


class BadParams(RxrError):
    pass


class BadConfig(RxrError):
    pass


class BadData(RxrError):
    pass


class BackendError(RxrError):
    pass
